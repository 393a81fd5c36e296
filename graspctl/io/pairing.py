"""Pairing colour and depth frames by header stamp, streaming so that a long bag never sits in memory."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass
class PairingStats:
    paired: int = 0
    unpaired_color: int = 0
    unpaired_depth: int = 0


@dataclass
class Stamped(Generic[T]):
    stamp_ns: int
    item: T


def pair_by_stamp(
    events: Iterable[tuple[str, Stamped[T]]],
    tolerance_ns: int,
    stats: PairingStats,
    on_unpaired: Callable[[Stamped[T]], None] | None = None,
) -> Iterator[tuple[Stamped[T], Stamped[T]]]:
    """Pair a time-ordered stream of ("color" | "depth", item) events.

    Each colour frame takes the nearest unused depth frame within the tolerance; each depth frame is
    used at most once. A colour frame is decided once the depth stream has passed its window (or ended),
    so only frames inside one tolerance window are buffered. `stats` counts what stayed unpaired, and
    `on_unpaired` is called with each such frame, colour or depth, once it is decided.
    """
    dropped = on_unpaired or (lambda _: None)
    colors: deque[Stamped[T]] = deque()
    depths: deque[Stamped[T]] = deque()
    newest_depth = None

    def decide(final: bool) -> Iterator[tuple[Stamped[T], Stamped[T]]]:
        while colors and (
            final or (newest_depth is not None and newest_depth > colors[0].stamp_ns + tolerance_ns)
        ):
            color = colors.popleft()
            while depths and depths[0].stamp_ns < color.stamp_ns - tolerance_ns:
                dropped(depths.popleft())
                stats.unpaired_depth += 1
            best = min(
                (d for d in depths if abs(d.stamp_ns - color.stamp_ns) <= tolerance_ns),
                key=lambda d: abs(d.stamp_ns - color.stamp_ns),
                default=None,
            )
            if best is None:
                dropped(color)
                stats.unpaired_color += 1
                continue
            depths.remove(best)
            stats.paired += 1
            yield color, best

    for kind, event in events:
        if kind == "color":
            colors.append(event)
        else:
            depths.append(event)
            newest_depth = event.stamp_ns if newest_depth is None else max(newest_depth, event.stamp_ns)
        yield from decide(final=False)
    yield from decide(final=True)
    stats.unpaired_depth += len(depths)
    for depth in depths:
        dropped(depth)
