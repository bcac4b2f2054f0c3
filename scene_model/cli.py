"""``cogreal scene``: generate, validate, publish and inspect Scene Models.

    cogreal scene generate --objects 50 --out scene.json
    cogreal scene validate scene.json
    cogreal scene publish scene.json --db sqlite:///cogreal.db
    cogreal scene show --db sqlite:///cogreal.db [--version 3] [--json]
    cogreal scene schema [--out docs/scene_model.schema.json]

Exit status: 0 ok, 2 bad input (the message names the field and the reason), 1 store failure.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from ._codec import parse_snapshot
from ._errors import SceneModelError, SnapshotValidationError, StoreRuntimeError
from ._faults import before_version_row
from ._models import SceneModel
from ._schema import scene_model_json_schema_text
from ._store import DEFAULT_URL, open_store
from ._synthetic import make_snapshot


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="scene_command", required=True, metavar="ACTION")

    g = sub.add_parser("generate", help="write a synthetic Scene Model JSON file")
    g.add_argument("--objects", type=int, default=20, help="number of objects (default 20)")
    g.add_argument("--out", type=Path, required=True, help="output JSON file")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--version", type=int, default=1, help="snapshot version (default 1)")
    g.add_argument("--scene-id", default="default")

    v = sub.add_parser("validate", help="check a Scene Model JSON file against the schema")
    v.add_argument("file", type=Path)

    p = sub.add_parser("publish", help="publish a Scene Model JSON file as a new version")
    p.add_argument("file", type=Path)
    p.add_argument("--db", default=DEFAULT_URL, help=f"store URL (default {DEFAULT_URL})")
    # fault injection for tests: pause inside the publish transaction after the rows are written
    p.add_argument("--pause-after-rows", type=float, default=None, help=argparse.SUPPRESS)

    s = sub.add_parser("show", help="print a stored version (the latest by default)")
    s.add_argument("--db", default=DEFAULT_URL, help=f"store URL (default {DEFAULT_URL})")
    s.add_argument("--version", type=int, default=None)
    s.add_argument("--scene-id", default="default")
    s.add_argument("--json", action="store_true", help="print the snapshot as JSON")

    c = sub.add_parser("schema", help="print (or write) the JSON Schema of the Scene Model")
    c.add_argument("--out", type=Path, default=None)


def _read(path: Path) -> SceneModel:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SnapshotValidationError(f"cannot read {path}: {exc.strerror}", field="file") from exc
    return parse_snapshot(data)


def _summary(snap: SceneModel) -> str:
    status = Counter(o.status.value for o in snap.objects)
    lines = [
        f"scene {snap.scene_id!r} version {snap.version} (schema {snap.schema_version}) "
        f"t={snap.timestamp:.1f}s",
        f"objects: {len(snap.objects)} ("
        + ", ".join(f"{k} {n}" for k, n in sorted(status.items()))
        + f"); merges {len(snap.merges)}; splits {len(snap.splits)}; gaussians {snap.gaussian_count}",
        f"{'id':>6}  {'label':<12} {'conf':>5}  {'centroid (m)':<24} {'cover':>5}  status",
    ]
    for o in snap.objects[:50]:
        c = ", ".join(f"{x:.2f}" for x in o.centroid)
        lines.append(
            f"{o.id:>6}  {o.label:<12} {o.label_confidence:>5.2f}  {c:<24} {o.coverage:>5.2f}  {o.status.value}"
        )
    if len(snap.objects) > 50:
        lines.append(f"... {len(snap.objects) - 50} more")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except StoreRuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except SceneModelError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    cmd = args.scene_command
    if cmd == "generate":
        if args.objects < 0:
            raise SnapshotValidationError(f"must be >= 0, got {args.objects}", field="--objects")
        if args.version < 1:
            raise SnapshotValidationError(f"must be >= 1, got {args.version}", field="--version")
        snap = make_snapshot(args.version, args.objects, seed=args.seed, scene_id=args.scene_id)
        try:
            args.out.write_text(snap.model_dump_json(indent=2) + "\n")
        except OSError as exc:
            raise SnapshotValidationError(f"cannot write {args.out}: {exc.strerror}", field="--out") from exc
        print(f"wrote {args.out}: version {snap.version}, {len(snap.objects)} objects")
        return 0
    if cmd == "validate":
        snap = _read(args.file)
        print(
            f"{args.file}: valid Scene Model {snap.schema_version}, version {snap.version}, "
            f"{len(snap.objects)} objects"
        )
        return 0
    if cmd == "schema":
        txt = scene_model_json_schema_text()
        if args.out is None:
            sys.stdout.write(txt)
        else:
            args.out.write_text(txt)
            print(f"wrote {args.out}")
        return 0
    if cmd == "publish":
        snap = _read(args.file)
        pause = args.pause_after_rows

        def _pause() -> None:
            print("rows-written", flush=True)
            time.sleep(pause)

        faults = contextlib.nullcontext() if pause is None else before_version_row(_pause)
        with open_store(args.db) as store, faults:
            v = store.publish(snap)
        print(f"published version {v} of scene {snap.scene_id!r} ({len(snap.objects)} objects) to {args.db}")
        return 0
    if cmd == "show":
        with open_store(args.db) as store:
            snap = (
                store.latest(args.scene_id)
                if args.version is None
                else store.at_version(args.version, args.scene_id)
            )
        print(snap.model_dump_json(indent=2) if args.json else _summary(snap))
        return 0
    raise SnapshotValidationError(f"unknown action {cmd!r}", field="action")  # argparse prevents this


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="cogreal scene", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
