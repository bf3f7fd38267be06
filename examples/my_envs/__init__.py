"""A package of envs of its own, as a user would write one: the `--gym-packages my_envs` example of docs/other_envs.md.

Importing it registers `MyMaze-v0`: a 4x4 maze with deterministic moves, -1 a step until the goal. The env keeps
its model in `P` and its state in `s`, as Gymnasium's toy-text envs do, so dynamic programming and exploring starts
work with it as with FrozenLake. `my_envs.classics` registers gym-classics2's envs.
"""

import gymnasium as gym
from gymnasium import spaces

MAZE = ("S..#", ".#..", ".#.#", "...G")  # S start, # wall, G goal
MOVES = ((-1, 0), (0, 1), (1, 0), (0, -1))  # up, right, down, left


class MyMaze(gym.Env):
    """The maze of MAZE: a cell index per state, four moves; a move into a wall or off the grid stays put."""

    def __init__(self) -> None:
        rows, cols = len(MAZE), len(MAZE[0])
        self.observation_space = spaces.Discrete(rows * cols)
        self.action_space = spaces.Discrete(4)
        self.P: dict[int, dict[int, list[tuple[float, int, float, bool]]]] = {}
        for r in range(rows):
            for c in range(cols):
                here = r * cols + c
                self.P[here] = {}
                for action, (dr, dc) in enumerate(MOVES):
                    if MAZE[r][c] == "G":
                        self.P[here][action] = [(1.0, here, 0.0, True)]
                        continue
                    nr, nc = r + dr, c + dc
                    if not (0 <= nr < rows and 0 <= nc < cols) or MAZE[nr][nc] == "#":
                        nr, nc = r, c
                    self.P[here][action] = [(1.0, nr * cols + nc, -1.0, MAZE[nr][nc] == "G")]
        self.s = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        self.s = 0
        return self.s, {}

    def step(self, action: int) -> tuple[int, float, bool, bool, dict]:
        _, self.s, reward, terminated = self.P[self.s][int(action)][0]
        return self.s, reward, terminated, False, {}


if "MyMaze-v0" not in gym.registry:
    gym.register("MyMaze-v0", entry_point=MyMaze, max_episode_steps=100)
