"""The controller firmware, written as embedded firmware is: integers only, explicit Q formats.

- :mod:`.fixedpoint` — 32-bit wrap and saturate, 64-bit products, table sine/cosine.
- :mod:`.constants` — the build step: robot, actuator and gains → integer constants (the only
  place floats appear, like a generated header).
- :mod:`.controller` — the control ISR (computed torque) and the setpoint interpolator; a test
  enforces that no float literal, true division or float function appears in it.
"""
