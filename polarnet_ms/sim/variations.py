"""A task's variations as data: the named values of each variation index and the instructions that name them.

A task declares its variations once, as RLBench enumerates them::

    variations = Variations.product(["open the {drawer} drawer", "slide the {drawer} drawer open"],
                                    drawer=("bottom", "middle", "top"))

and the base env decodes the index: ``variation_count`` is ``len(variations)``, ``instructions(v)``
fills the templates with variation ``v``'s values, and the episode's hooks read the values by name
(``values.drawer``), never the index. A template is a ``str.format`` string over the axes (a value
is formatted with ``format()``: a :class:`~polarnet_ms.sim.colors.Colour` writes its name), or, for
sentences no format string writes (push_buttons' sequences of one to three colours), a function
of the values.

Variations that are not a product of their axes (push_buttons' 50 prefixes of colour permutations,
close_jar's colour with the jar it paints) are listed row by row (:meth:`Variations.listed`); groups
with their own templates (place_cups: one cup, then two or three) are joined with ``+``, the right
group's indices following the left's, so appending values keeps every existing index's meaning.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Union

Template = Union[str, Callable[["Values"], str]]


class VariationError(ValueError):
    """A variation index outside ``range(variation_count)``."""


class Values(Mapping):
    """One variation's named values, read-only: ``values.drawer`` or ``values["drawer"]``; ``**values``
    fills a template."""

    __slots__ = ("_named",)

    def __init__(self, named: Mapping[str, Any] | Iterable[tuple[str, Any]] = ()):
        object.__setattr__(self, "_named", dict(named))

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self._named[name]
        except KeyError:
            raise AttributeError(f"no variation value {name!r} (the axes are {', '.join(self._named)})") from None

    def __setattr__(self, name, value):
        raise AttributeError("a variation's values are read-only")

    def __getitem__(self, name: str):
        return self._named[name]

    def __iter__(self):
        return iter(self._named)

    def __len__(self) -> int:
        return len(self._named)

    def __reduce__(self):
        return Values, (self._named,)

    def __repr__(self) -> str:
        return "Values(" + ", ".join(f"{k}={v!r}" for k, v in self._named.items()) + ")"


def fill(template: Template, values: Values) -> str:
    """One instruction: ``template`` formatted with the values (or called with them)."""
    return template(values) if callable(template) else template.format(**values)


@dataclass(frozen=True)
class Variations:
    """Variation index -> (its named values, its instruction templates), in RLBench's index order."""

    entries: tuple[tuple[Values, tuple[Template, ...]], ...]

    @classmethod
    def product(cls, templates: Sequence[Template], **axes: Sequence) -> Variations:
        """Every combination of the axes' values, the last axis varying fastest (``itertools.product``):
        ``product(T, colour=COLORS, count=(2, 3, 4))`` makes index ``3 c + k`` colour ``COLORS[c]``, count
        ``2 + k``. With one axis it is that axis's list."""
        return cls.listed(templates, tuple(axes), itertools.product(*axes.values()))

    @classmethod
    def listed(cls, templates: Sequence[Template], axes: Sequence[str], rows: Iterable[Sequence]) -> Variations:
        """One variation per row of values, named by ``axes``, in the rows' order (for variations that are
        not a product of their axes)."""
        axes, templates = tuple(axes), tuple(templates)
        entries = []
        for row in rows:
            row = tuple(row)
            if len(row) != len(axes):
                raise ValueError(f"variation row {row!r} has {len(row)} values for the axes {axes}")
            entries.append((Values(zip(axes, row)), templates))
        if not entries:
            raise ValueError("no variations")
        return cls(tuple(entries))

    def __add__(self, other: Variations) -> Variations:
        """These variations, then ``other``'s (their indices follow): the same axes, each group its templates."""
        if set(other.axes) != set(self.axes):
            raise ValueError(f"cannot join variations over the axes {self.axes} and {other.axes}")
        return Variations(self.entries + other.entries)

    @property
    def axes(self) -> tuple[str, ...]:
        return tuple(self.entries[0][0])

    def __len__(self) -> int:
        return len(self.entries)

    def _entry(self, index: int):
        if isinstance(index, bool) or not 0 <= index < len(self.entries):
            raise VariationError(f"variation {index} out of range 0..{len(self.entries) - 1}")
        return self.entries[int(index)]

    def values(self, index: int) -> Values:
        """The named values of variation ``index``."""
        return self._entry(index)[0]

    def templates(self, index: int) -> tuple[Template, ...]:
        return self._entry(index)[1]

    def instructions(self, index: int) -> list[str]:
        """Every instruction of variation ``index``, its templates filled (``[0]`` is PerAct's)."""
        values, templates = self._entry(index)
        return [fill(t, values) for t in templates]

    def index(self, **named) -> int:
        """The first variation whose values include ``named`` (``index(drawer="top")``)."""
        for i, (values, _) in enumerate(self.entries):
            if all(k in values and values[k] == v for k, v in named.items()):
                return i
        raise KeyError(f"no variation with {named}")
