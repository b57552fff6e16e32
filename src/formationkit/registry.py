"""A registry of named entries (vehicle kinds, protocol kinds): what scenarios may name."""

from __future__ import annotations

from typing import Generic, Protocol, TypeVar

from .errors import ScenarioError

__all__ = ["Registry"]


class _Named(Protocol):
    kind: str


E = TypeVar("E", bound=_Named)


class Registry(Generic[E]):
    """Entries by their ``kind``.

    Parameters
    ----------
    what : str
        What an entry is, for messages (``"vehicle kind"``).
    how : str
        How to add one, for messages (``"formationkit.plants.registry.register_plant"``).
    """

    def __init__(self, what: str, how: str) -> None:
        self.what, self.how = what, how
        self._entries: dict[str, E] = {}

    def register(self, entry: E, *, replace: bool = False) -> E:
        """Add ``entry``; refuses to shadow another entry of the same kind unless ``replace``."""
        known = self._entries.get(entry.kind)
        if known is not None and known is not entry and not replace:
            raise ValueError(f"{self.what} {entry.kind!r} is already registered (pass replace=True to override it)")
        self._entries[entry.kind] = entry
        return entry

    def unregister(self, kind: str) -> None:
        self._entries.pop(kind, None)

    def kinds(self) -> list[str]:
        return sorted(self._entries)

    def get(self, kind: str, *, where: str) -> E:
        """The entry of ``kind``; a ScenarioError naming the key ``where`` and the registered kinds otherwise."""
        entry = self._entries.get(str(kind))
        if entry is None:
            raise ScenarioError(
                f"{where} = {kind!r}: unknown {self.what}; registered: {self.kinds()} ({self.how} adds one)"
            )
        return entry
