"""pandas, an optional extra of the API: imported only when a table is asked for, and a clear error without it."""

from __future__ import annotations

from types import ModuleType

from gridswarm.errors import GridswarmError
from gridswarm.extras import missing_extra


class MissingExtraError(GridswarmError):
    """An API call needs a package of one of gridswarm's extras that is not installed; the message says which."""


def pandas() -> ModuleType:
    """The pandas module, or a `MissingExtraError` naming the extra that brings it."""
    try:
        import pandas as pd
    except ModuleNotFoundError as exc:
        hint = missing_extra(exc) or "pip install 'gridswarm[pandas]'"
        raise MissingExtraError(f"a DataFrame needs pandas: {hint.removeprefix('this command needs pandas, ')}") \
            from None
    return pd
