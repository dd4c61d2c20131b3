"""Time-domain ring-road simulation of the platoon models of :mod:`stability`."""
