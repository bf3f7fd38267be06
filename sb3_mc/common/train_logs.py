"""What the tabular algorithms log, as SB3's algorithms do: episodes, fps, episode return and length, and each
algorithm's own `train/` figures."""

from __future__ import annotations

import sys
import time

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.utils import safe_mean

__all__ = ["TrainLogs", "logger_is_read"]


def logger_is_read(logger: Logger) -> bool:
    """Whether anything sees what is recorded: an output format, or a Logger subclass with its own record or dump.

    SB3's algorithms record whatever the logger; a plain Logger without output formats would only throw the
    values away at its next dump, so the dumps (up to one per step with many envs) are skipped.
    """
    cls = type(logger)
    return bool(logger.output_formats) or cls.record is not Logger.record or cls.dump is not Logger.dump


class TrainLogs(BaseAlgorithm):
    """The part of `TabularMonteCarlo` that logs (not used on its own): `dump_logs` and the records behind it."""

    _n_updates: int

    def _record_train_stats(self) -> None:
        """Subclasses record their `train/` figures here."""

    def dump_logs(self) -> None:
        """Write the logs: episodes, fps, episode return and length, and the subclass's `train/` figures."""
        self._record_logs()
        self.logger.dump(step=self.num_timesteps)

    def _record_logs(self) -> None:
        """Record (without dumping) what `dump_logs` writes."""
        time_elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / time_elapsed)
        self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", safe_mean([ep["r"] for ep in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([ep["l"] for ep in self.ep_info_buffer]))
        if self.ep_success_buffer:
            self.logger.record("rollout/success_rate", safe_mean(self.ep_success_buffer))
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(time_elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self._record_train_stats()
