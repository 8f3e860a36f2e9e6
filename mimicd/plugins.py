"""Classes that installed packages register under entry points: mimicd's methods
(``mimicd.methods``) and environments' evaluators (``mimicd.environments``), its own included
(``pyproject.toml``), so that another package adds one without mimicd importing it."""

from __future__ import annotations

from importlib.metadata import entry_points


def registered(group: str, name: str, base: type, what: str, of: str) -> type:
    """The class registered as ``name`` in the entry-point group ``group``, checked to be a
    ``base``; the errors call it the ``what`` for the ``of`` ``name`` (e.g. "policy class",
    "method")."""
    found = entry_points(group=group, name=name)
    if not found:
        known = sorted(e.name for e in entry_points(group=group))
        raise ValueError(
            f"no {what} is registered for {of} {name!r} (entry-point group {group!r} holds "
            f"{known}); where mimicd is installed from a checkout, `uv sync` registers them again"
        )
    cls = next(iter(found)).load()
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise TypeError(f"the entry point {name!r} of {group!r} is not a {what}")
    return cls
