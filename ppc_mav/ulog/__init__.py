"""PX4's ULog format: :mod:`.encoder` makes the bytes (sans I/O), :mod:`.sink`
puts them in a crash-safe file without stalling the caller."""
