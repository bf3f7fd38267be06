"""What the tests of `sb3_mc.OffPolicyMonteCarloControl` share: a model made the same way."""

from __future__ import annotations

from sb3_mc import OffPolicyMonteCarloControl


def make_model(env, **kwargs) -> OffPolicyMonteCarloControl:
    return OffPolicyMonteCarloControl("TabularPolicy", env, **kwargs)
