"""The core's errors: `SeilError` (defined in `envs.errors`, the lowest layer, and re-exported here)
and `PolicyError`, shared by the policy (`seil_core.policy`, which imports torch) and the actors
that run it (`seil_core.actors`, which must not), so it lives apart from both.

Every project exception derives from `SeilError`: StoreError and StoreDamage (`seil_core.store`),
SelectorError, SelectionError, ConfigError, PolicyError, DemoError, LiberoImportError,
EAugError (`envs.eaug`) and ReportError (`flows.report`).
"""

from __future__ import annotations

from envs.errors import SeilError


class PolicyError(SeilError, ValueError):
    """A checkpoint, pool or observation does not fit the policy, or a policy cannot run where it was
    asked to; the message names the file, key or value and both sides."""


__all__ = ["PolicyError", "SeilError"]
