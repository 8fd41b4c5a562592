"""The MAVLink ring: a sans-I/O codec and the UDP endpoint around it."""
