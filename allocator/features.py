"""Feature tables {feature: amount}: a robot's capabilities, a task's requirements (docs/method.md sec. 12).

No numpy here: robot processes read scenarios without it.
"""

from __future__ import annotations

from mrta import validate

# A capability or requirement's largest value (kg, counts of cameras: far below it).
MAX_AMOUNT = 1e6
MAX_FEATURES = 32


def feature_map(value: object, where: str) -> dict[str, float]:
    """A {feature: amount >= 0} table (capabilities, requirements), validated; names are ids."""
    if not isinstance(value, dict):
        raise validate.Invalid(validate.BAD_FIELD, f"{where}: expected a table of feature = number")
    if len(value) > MAX_FEATURES:
        raise validate.Invalid(validate.BAD_SHAPE, f"{where}: {len(value)} features, at most {MAX_FEATURES}")
    return {
        validate.identifier(k, f"{where} key"): float(validate.number(v, f"{where}.{k}", lo=0.0, hi=MAX_AMOUNT))
        for k, v in value.items()
    }
