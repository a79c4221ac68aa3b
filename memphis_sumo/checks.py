"""Command-line number checks shared by the commands: one `UserError` naming the option, the
value and what was expected (argparse only checks that a value parses as int/float)."""

from __future__ import annotations

import math

# SUMO, randomTrips and duarouter read --seed as a signed 32-bit int; episode k of a run uses
# seed + k, so the whole range of seeds a command uses must fit.
MAX_SEED = 2**31 - 1


def check_seed(seed: int, option: str = "--seed", count: int = 1) -> None:
    """`seed` .. `seed + count - 1` all within [0, MAX_SEED]."""
    from memphis_sumo.errors import UserError

    if not 0 <= seed <= MAX_SEED - max(count - 1, 0):
        top = MAX_SEED - max(count - 1, 0)
        raise UserError(f"{option} {seed}: expected an integer in [0, {top}]")


def check_number(
    value: float | None,
    option: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    above: float | None = None,
    what: str = "a finite number",
) -> None:
    """A finite number within the bounds given (None passes: the option was not given)."""
    from memphis_sumo.errors import UserError

    if value is None:
        return
    parts = []
    if above is not None:
        parts.append(f"> {above:g}")
    if minimum is not None:
        parts.append(f">= {minimum:g}")
    if maximum is not None:
        parts.append(f"<= {maximum:g}")
    expected = what + (" " + " and ".join(parts) if parts else "")
    ok = math.isfinite(value)
    ok = ok and (above is None or value > above) and (minimum is None or value >= minimum)
    ok = ok and (maximum is None or value <= maximum)
    if not ok:
        raise UserError(f"{option} {value:g}: expected {expected}")


def check_int(value: int | None, option: str, *, minimum: int, maximum: int | None = None) -> None:
    """An integer within [minimum, maximum] (None passes)."""
    from memphis_sumo.errors import UserError

    if value is None:
        return
    if value < minimum or (maximum is not None and value > maximum):
        bounds = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise UserError(f"{option} {value}: expected an integer {bounds}")
