"""Where view sets come from: three-view folders (`NAME_0.pcd`... + `NAME_tf.txt`) or any capture source
(captures grouped by the `scene` of their labels, else all captures as one set)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from graspctl.errors import CaptureFailure, InputError
from graspctl.io.source_base import every_capture
from graspctl.io.sources import open_captures
from graspctl.io.threeview import find_sets, read_three_view, sets_without_tf
from graspctl.pipeline.registration import ViewSet, views_from_captures


def view_sets(
    path: str | Path, use_poses: bool = True, name: str | None = None, skip_failures: bool = False
) -> Iterator[ViewSet | CaptureFailure]:
    """The view sets of a three-view folder or a capture source. With `skip_failures` a set that cannot
    be read (a bad tf file, a damaged view, views without their tf file) comes out as a
    `CaptureFailure` named by the set, and the others follow."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file or folder")
    if path.is_dir() and ((names := find_sets(path)) or sets_without_tf(path)):
        lacking = sets_without_tf(path)
        if name is not None and name not in names:
            raise InputError(path, f"no three-view set {name!r} (sets: {', '.join(names)})")
        for set_name in [name] if name else sorted(names + lacking):
            try:
                if set_name in lacking:
                    raise InputError(path / f"{set_name}_tf.txt", f"set {set_name} has views but no tf file")
                views = read_three_view(path, set_name)
            except InputError as err:
                if not skip_failures:
                    raise
                yield CaptureFailure(set_name, err)
                continue
            poses = views.T_ref_view if use_poses else None
            ids = [f"{set_name}_{k}" for k in range(len(views.views))]
            yield ViewSet(set_name, views.views, poses, views.reference_view, ids)
        return
    groups: dict[str, list] = {}
    with open_captures(path) as source:
        captures_read = list(every_capture(source))
    for capture in captures_read:
        scene = capture.labels.extras.get("scene") if capture.labels else None
        groups.setdefault("all" if scene is None else f"scene{int(scene):04d}", []).append(capture)
    if name is not None:
        if name not in groups:
            raise InputError(path, f"no view set {name!r} (sets: {', '.join(groups)})")
        groups = {name: groups[name]}
    for group, captures in groups.items():
        if len(captures) < 2:
            raise InputError(path, f"set {group} has {len(captures)} view; registration needs at least two")
        yield views_from_captures(group, captures, use_poses)
