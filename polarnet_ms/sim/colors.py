"""RLBench's colour list (rlbench/const.py): index order is variation order in many tasks."""

from typing import NamedTuple


class Colour(NamedTuple):
    """A named colour (a plain ``(name, rgb)`` tuple too); an instruction template writes its name:
    ``"the {colour} jar".format(colour=COLORS[0])`` is ``"the red jar"``."""
    name: str
    rgb: tuple[float, float, float]

    def __format__(self, spec: str) -> str:
        return format(self.name, spec)


COLORS: list[Colour] = [Colour(name, rgb) for name, rgb in [
    ("red", (1.0, 0.0, 0.0)), ("maroon", (0.5, 0.0, 0.0)), ("lime", (0.0, 1.0, 0.0)),
    ("green", (0.0, 0.5, 0.0)), ("blue", (0.0, 0.0, 1.0)), ("navy", (0.0, 0.0, 0.5)),
    ("yellow", (1.0, 1.0, 0.0)), ("cyan", (0.0, 1.0, 1.0)), ("magenta", (1.0, 0.0, 1.0)),
    ("silver", (0.75, 0.75, 0.75)), ("gray", (0.5, 0.5, 0.5)), ("orange", (1.0, 0.5, 0.0)),
    ("olive", (0.5, 0.5, 0.0)), ("purple", (0.5, 0.0, 0.5)), ("teal", (0.0, 0.5, 0.5)),
    ("azure", (0.0, 0.5, 1.0)), ("violet", (0.5, 0.0, 1.0)), ("rose", (1.0, 0.0, 0.5)),
    ("black", (0.0, 0.0, 0.0)), ("white", (1.0, 1.0, 1.0)),
]]
