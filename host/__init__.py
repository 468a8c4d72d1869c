"""The host: plans energy-optimal joint paths offline and (later) streams them to the controller."""
