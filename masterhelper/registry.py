"""Registries of extensions by name: allocators, plant engines, robust variants,
trajectory types.

Each is a :class:`Registry` (a dict in registration order) filled by its class
decorator; a second registration under a name already held raises
:class:`~masterhelper.errors.DuplicateName`, and a lookup of an unknown name
raises :class:`~masterhelper.errors.InvalidValue` naming the close matches.
"""

from __future__ import annotations

from typing import Generic, TypeVar

from .errors import DuplicateName, InvalidValue, close_matches

T = TypeVar("T")


class Registry(dict, Generic[T]):
    """Classes by name, in registration order.

    Args:
        kind: What it holds, for messages (``"allocator"``, ``"plant engine"``).
        field: The scenario key that names an entry (``"control.allocator"``).
        attribute: The class attribute holding an entry's name.
    """

    def __init__(self, kind: str, field: str, attribute: str = "name"):
        super().__init__()
        self.kind, self.field, self.attribute = kind, field, attribute

    def register(self, cls: type[T]) -> type[T]:
        """Add ``cls`` under its name (class decorator).

        Raises:
            InvalidValue: the class has no name.
            DuplicateName: the name is taken (the first registration is kept).
        """
        name = getattr(cls, self.attribute, "")
        if not name or not isinstance(name, str):
            raise InvalidValue(f"{self.kind}.{self.attribute}", name,
                               f"a registered {self.kind} needs a name")
        if name in self:
            raise DuplicateName(self.kind, name, self[name])
        self[name] = cls
        return cls

    def names(self) -> tuple[str, ...]:
        """Every registered name, in registration order."""
        return tuple(self)

    def lookup(self, name: object, field: str | None = None) -> type[T]:
        """The class registered as ``name``.

        Raises:
            InvalidValue: no such entry (field ``field`` or the registry's), with
                the closest names.
        """
        try:
            return self[name]
        except (KeyError, TypeError):
            names = self.names()
            hint = close_matches(str(name), names)
            sug = f"; did you mean {hint[0]!r}?" if hint else ""
            raise InvalidValue(field or self.field, name,
                               f"expected one of {names}{sug}") from None
