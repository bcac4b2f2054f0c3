"""Ray grounding: the vectorised slab test agrees with the per-object reference; deixis sources."""

from __future__ import annotations

import math
import random

import pytest
from pydantic import ValidationError
from router_scenes import room

from router import Grounding, Ray, RouterInputError, cast_ray, cast_ray_reference, ground
from scene_model import OBB, SceneModel, make_snapshot


def test_hits_the_pointed_chair(scene: SceneModel) -> None:
    hit = cast_ray(scene, Ray(origin=(4.0, 0.5, 1.6), direction=(2.0, 2.5, -1.15)))
    assert hit is not None and hit.kind == "object" and hit.object_id == 3
    assert hit.distance == pytest.approx(math.dist((4.0, 0.5, 1.6), hit.point))


def test_floor_point(scene: SceneModel) -> None:
    hit = cast_ray(scene, Ray(origin=(4.0, 0.5, 1.6), direction=(-1.0, 1.0, -1.6)))
    assert hit is not None and hit.kind == "floor" and hit.object_id is None
    assert hit.point == pytest.approx((3.0, 1.5, 0.0))
    assert hit.distance == pytest.approx(math.sqrt(1 + 1 + 1.6**2))


def test_upward_ray_misses(scene: SceneModel) -> None:
    assert cast_ray(scene, Ray(origin=(4.0, 0.5, 1.6), direction=(0.0, 0.0, 1.0))) is None


def test_nearest_box_wins(scene: SceneModel) -> None:
    """A horizontal ray along y = 3 at chair height meets chair 1 (x = 2) before chairs 2 and 3."""
    hit = cast_ray(scene, Ray(origin=(0.5, 3.0, 0.5), direction=(1.0, 0.0, 0.0)), floor=False)
    assert hit is not None and hit.object_id == 1 and hit.distance == pytest.approx(1.25)


def test_zero_direction_is_refused() -> None:
    with pytest.raises(ValidationError):
        Ray(origin=(0, 0, 0), direction=(0, 0, 0))


def test_oriented_box() -> None:
    """A box rotated 45 degrees: a ray that clips the AABB corner misses the OBB."""
    s = make_snapshot(1, 1, seed=1)
    o = s.objects[0]
    c = math.cos(math.pi / 4)
    rot = ((c, -c, 0.0), (c, c, 0.0), (0.0, 0.0, 1.0))
    o2 = o.model_copy(
        update={
            "obb": OBB(center=(5.0, 4.0, 0.5), extent=(1.0, 1.0, 1.0), rotation=rot),
            "centroid": (5.0, 4.0, 0.5),
        }
    )
    from scene_model import AABB

    h = math.sqrt(2) / 2
    o2 = o2.model_copy(update={"aabb": AABB(min=(5 - h, 4 - h, 0.0), max=(5 + h, 4 + h, 1.0))})
    scene = s.model_copy(update={"objects": (o2,)})
    corner_ray = Ray(
        origin=(8.6, 1.6, 0.5), direction=(-1.0, 1.0, 0.0)
    )  # crosses the AABB corner, misses the OBB
    assert cast_ray(scene, corner_ray, floor=False) is None
    assert cast_ray_reference(scene, corner_ray, floor=False) is None
    centre_ray = Ray(origin=(5.0, 0.0, 0.5), direction=(0.0, 1.0, 0.0))
    hit = cast_ray(scene, centre_ray, floor=False)
    assert hit is not None and hit.distance == pytest.approx(4.0 - h, abs=1e-9)


def test_fast_path_matches_reference() -> None:
    scene = make_snapshot(1, 300, seed=7)
    rng = random.Random(3)
    for _ in range(150):
        o = (rng.uniform(-1, 11), rng.uniform(-1, 9), rng.uniform(0.2, 2.5))
        d = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 0.3))
        if max(abs(c) for c in d) < 1e-3:
            continue
        ray = Ray(origin=o, direction=d)
        for floor in (True, False):
            a, b = cast_ray(scene, ray, floor=floor), cast_ray_reference(scene, ray, floor=floor)
            assert (a is None) == (b is None)
            if a is not None and b is not None:
                assert (a.kind, a.object_id) == (b.kind, b.object_id)
                assert a.distance == pytest.approx(b.distance, abs=1e-9)


def test_ground_prefers_selection(scene: SceneModel) -> None:
    ref, hit = ground(
        scene, Grounding(selected_ids=(20,), ray=Ray(origin=(4.0, 0.5, 1.6), direction=(2.0, 2.5, -1.15)))
    )
    assert ref.source == "selection" and ref.object_id == 20 and hit is None
    ref, hit = ground(scene, Grounding(ray=Ray(origin=(4.0, 0.5, 1.6), direction=(2.0, 2.5, -1.15))))
    assert ref.source == "ray" and ref.object_id == 3 and hit is not None
    ref, _ = ground(scene, Grounding())
    assert ref.source == "none"


def test_unknown_selection_is_an_input_error() -> None:
    with pytest.raises(RouterInputError) as e:
        ground(room(), Grounding(selected_ids=(999,)))
    assert e.value.field == "grounding.selected_ids"
