"""The keys under which a tabular policy's tables are saved: a file format apart from the attributes' names.

A policy keeps its tables as torch buffers named for what they are (`q_tensor`, beside the model's numpy
`q_table`), and saves them under the keys the format has always used (`q_table`, ...), so that models saved
before keep loading and `get_parameters()["policy"]` keeps its keys.
"""

from __future__ import annotations

from typing import Any, ClassVar

from torch import nn

__all__ = ["SavedTableKeys"]


class SavedTableKeys(nn.Module):
    """A module whose buffers `SAVED_KEYS` (attribute name -> state-dict key) are saved and loaded under their keys."""

    SAVED_KEYS: ClassVar[dict[str, str]] = {}

    def _save_to_state_dict(self, destination: Any, prefix: str, keep_vars: bool) -> None:
        super()._save_to_state_dict(destination, prefix, keep_vars)
        for name, key in self.SAVED_KEYS.items():
            if prefix + name in destination:
                destination[prefix + key] = destination.pop(prefix + name)

    def _load_from_state_dict(self, state_dict: Any, prefix: str, *args: Any, **kwargs: Any) -> None:
        for name, key in self.SAVED_KEYS.items():
            if prefix + key in state_dict:
                state_dict[prefix + name] = state_dict.pop(prefix + key)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
