# Type signature of the compiled hardware step built from _hardware.c.
from collections.abc import Sequence

State = tuple[float, float, float, float, float, float]
Energies = tuple[float, float, float, float, float]

def run(
    state: Sequence[float], params: Sequence[float], duty: Sequence[float], substeps: int, dt: float, /
) -> tuple[State, Energies, tuple[float, ...]]: ...
