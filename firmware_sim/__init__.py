"""The virtual controller: fixed-point firmware and the simulated hardware it drives.

``python -m firmware_sim serve`` (``armsim-device serve``) runs it as a process behind a serial port
or a CAN adapter.
"""
