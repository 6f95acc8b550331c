"""`SeilError`: the base of every exception this project raises for an expected failure.

It lives in the lowest layer so that `envs/` (the simulator layer, which imports nothing from
`seil_core/` or `flows/`) can derive its errors from it too; `seil_core.errors` re-exports it.
The message of an expected failure names the bad value, what was expected and where it came from.

`exit_code` is what the `seil` command exits with when the error reaches it (flows/cli.py
`fail`): 2 for bad input (an option or value, a missing or wrong-kind file, an invalid config),
1 for a failure (a damaged store, a run that failed, a simulator error). Subclasses that are
failures set it to 1.
"""

from __future__ import annotations


class SeilError(Exception):
    """An expected failure; its message is meant for the user (one line once whitespace is joined)."""

    exit_code: int = 2  # bad input; failures (StoreDamage, DemoError, EAugError) set 1
