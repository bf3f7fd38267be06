"""Facts of the default 4x3 world that several test files check against (see shared/REFERENCE.md)."""

import numpy as np

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3
EYE = np.eye(4)
START, OBSTACLE, GOOD, BAD = 8, 5, 3, 7
FREE_STATES = (0, 1, 2, 4, 6, 8, 9, 10, 11)
# Next state of each free cell under deterministic moves, in action order (UP, RIGHT, DOWN, LEFT),
# worked out by hand from the picture of the world.
DETERMINISTIC_NEXT = {
    0: (0, 1, 4, 0),
    1: (1, 2, 1, 0),
    2: (2, 3, 6, 1),
    4: (0, 4, 8, 4),
    6: (2, 7, 10, 6),
    8: (4, 9, 8, 8),
    9: (9, 10, 9, 8),
    10: (6, 11, 10, 9),
    11: (7, 11, 11, 10),
}
