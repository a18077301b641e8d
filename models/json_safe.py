"""Values as strict JSON takes them: every NaN / inf float becomes None (``null``).

Strict JSON (RFC 8259) has no NaN or infinity; Python's :mod:`json` writes them as bare
``NaN`` / ``Infinity`` unless ``allow_nan=False``, which then raises. The run reports of
``sim`` (``report.json``'s Table I errors) and the files the CLIs write go through
:func:`json_safe` first, so a missing measurement reads as ``null`` everywhere.
"""

from __future__ import annotations

import math


def json_safe(obj):
    """``obj`` with every NaN / inf float replaced by None (strict JSON has no NaN).

    Args:
        obj: Floats, dicts, lists and tuples (walked recursively; tuples become lists);
            anything else is returned as given.

    Returns:
        The same structure with non-finite floats as None.
    """
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


__all__ = ["json_safe"]
