"""The vehicle around the controller: modes, arming, parameters, setpoints,
telemetry (sans-I/O, :mod:`.vehicle`) and the process that runs it."""
