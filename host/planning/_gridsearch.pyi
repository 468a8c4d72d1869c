# Type signature of the compiled kernel built from _gridsearch.c.
import numpy as np

def search(
    costs: np.ndarray,
    start_row: int,
    start_col: int,
    goal_row: int,
    goal_col: int,
    mode: int,
    heuristic: bool,
    /,
) -> tuple[float, int, bytes] | None: ...
