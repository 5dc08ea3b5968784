"""Error types shared by the models.

Every check on user input raises one of these with a message that names the
offending quantity, its value and what was expected, so that a caller (the
command line, an FMU adapter, a campaign) can report it without a traceback.
"""


class ModelInputError(ValueError):
    """An input, parameter or state value is not acceptable (NaN, out of range, ...)."""


class VehicleFileError(ValueError):
    """A vehicle description file is missing a field or holds a value that makes no sense."""


def require_finite(name, value):
    """Return float(value), or raise ModelInputError naming `name` if it is NaN/inf/not a number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelInputError(f"{name} = {value!r} is not a number") from None
    if v - v != 0.0:        # NaN or +-inf (inf - inf is NaN); 0.0 for every finite v
        raise ModelInputError(f"{name} = {v} is not finite; expected a finite number")
    return v


def require_range(name, value, lo, hi, unit=""):
    """Return float(value) if finite and lo <= value <= hi, else raise ModelInputError."""
    v = require_finite(name, value)
    if not (lo <= v <= hi):
        u = f" {unit}" if unit else ""
        raise ModelInputError(f"{name} = {v}{u} is outside the allowed range [{lo}, {hi}]{u}")
    return v
