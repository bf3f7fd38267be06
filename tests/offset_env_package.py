"""A user's env package whose spaces do not start at 0: registers OffsetWalk-v0.

Positions 10..14 (`Discrete(5, start=10)`), 10 ends the episode with -1 and 14 with +1, the walk starts at 12;
actions 1 (left) and 2 (right) (`Discrete(2, start=1)`) move as told with probability 0.9, else stay. The env keeps
a toy-text model `P` in 0-based indices, as such packages write it: state i is position 10 + i, action j is
action 1 + j. It keeps its position in `pos`, not `s`.
"""

import gymnasium as gym
from gymnasium import spaces

FIRST, LAST, START = 10, 14, 12


def walk_model() -> dict:
    model = {}
    for i in range(LAST - FIRST + 1):
        model[i] = {}
        for j, move in enumerate((-1, 1)):
            if i in (0, LAST - FIRST):
                model[i][j] = [(1.0, i, 0.0, True)]
                continue
            outcomes = []
            for prob, nxt in ((0.9, i + move), (0.1, i)):
                end = nxt in (0, LAST - FIRST)
                reward = (1.0 if nxt else -1.0) if end else 0.0
                outcomes.append((prob, nxt, reward, end))
            model[i][j] = outcomes
    return model


class OffsetWalk(gym.Env):
    observation_space = spaces.Discrete(LAST - FIRST + 1, start=FIRST)
    action_space = spaces.Discrete(2, start=1)

    def __init__(self) -> None:
        self.P = walk_model()
        self.pos = START

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = START
        return self.pos, {}

    def step(self, action):
        outcomes = self.P[self.pos - FIRST][int(action) - 1]
        k = int(self.np_random.choice(len(outcomes), p=[prob for prob, *_ in outcomes]))
        _, nxt, reward, terminated = outcomes[k]
        self.pos = FIRST + nxt
        return self.pos, reward, terminated, False, {}


if "OffsetWalk-v0" not in gym.registry:
    gym.register("OffsetWalk-v0", entry_point=OffsetWalk, max_episode_steps=50)
