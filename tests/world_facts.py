"""Facts of the default 4x3 world (Russell & Norvig, Artificial Intelligence: A Modern Approach, 3rd ed., Figure
17.1) that several test files check against."""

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

# A 1x3 corridor with deterministic moves: cells 0, 1 and the terminal 2 (+1); every other step pays -0.25
# (exactly representable in float32, so its returns are exact). UP and DOWN bump into the edge and stay.
CORRIDOR = {
    "rows": 1,
    "cols": 3,
    "obstacles": (),
    "terminals": {(0, 2): 1.0},
    "step_reward": -0.25,
    "transition": np.eye(4).tolist(),
    "start": (0, 0),
}
