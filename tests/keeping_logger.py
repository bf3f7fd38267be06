"""`KeepingLogger`: an SB3 logger that writes nothing and keeps what was recorded, for the tests that read it."""

from stable_baselines3.common.logger import Logger


class KeepingLogger(Logger):
    """A logger with no output formats that keeps what was recorded (as SB3's tests' InMemoryLogger) and counts
    its dumps."""

    def __init__(self) -> None:
        super().__init__(folder=None, output_formats=[])
        self.dumps = 0

    def dump(self, step: int = 0) -> None:
        self.dumps += 1
