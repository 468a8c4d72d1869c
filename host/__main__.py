"""``python -m host`` is ``armhost``."""

from host.cli import entry

if __name__ == "__main__":  # a process-pool worker started by "spawn" imports this as __mp_main__
    entry()
