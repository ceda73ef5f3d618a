"""User-facing errors: one line that names the offending field and value."""

import numpy as np


class JamstressError(ValueError):
    """Bad user input or a bad file. Its message is one line naming the field and the value."""


def fail(field: str, value, why: str) -> "JamstressError":
    """Build the standard one-line error: ``<field> = <value>: <why>``."""
    if isinstance(value, (tuple, list, np.ndarray)):
        value = tuple(np.asarray(value).tolist()) if np.asarray(value).dtype != object else tuple(value)
    elif isinstance(value, np.generic):
        value = value.item()
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return JamstressError(f"{field} = {text}: {why}")


def one_line(exc, source: str = "", default_key: str = "config") -> "JamstressError":
    """The first error of a pydantic ``ValidationError`` as ``[source: ]key = value: message``; a check that
    raised a JamstressError itself (it names its field) keeps its own words, behind the key path."""
    err = exc.errors()[0]
    key = ".".join(str(x) for x in err["loc"])
    own = err.get("ctx", {}).get("error")
    if isinstance(own, JamstressError):
        e = JamstressError(f"{key}.{own}" if key else str(own))
    else:
        e = fail(key or default_key, err.get("input"), err["msg"])
    return JamstressError(f"{source}: {e}") if source else e
