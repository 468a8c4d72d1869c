"""What the command lines of both programs, ``armhost`` (host/) and ``armsim-device``
(firmware_sim/), share — not the wire contract, which is the rest of :mod:`protocol`, and which
nothing here is part of:

- :mod:`~protocol.cli.launch` — how both start: Ctrl-C handled from the first instruction;
- :mod:`~protocol.cli.console` — the terminal conventions (Ctrl-C, a closed stdout, encodings, log
  lines, ``error: …`` and the exit status);
- :mod:`~protocol.cli.link_options` — the one set of link options (``--serial``, python-can's bus
  options, ``--node``, ``--log``), parsed and opened.

It imports nothing on its own: :mod:`~protocol.cli.launch` must load before anything else.
"""
