"""Frames of the intersection: not blank, vehicles where the projection puts them, facing
their heading, cues that show (blue vs red, car vs truck), nuisance that is deterministic
per seed, and bad input refused with the problem named."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pygame")

from inverse_games.rendering import (  # noqa: E402
    VEHICLE_SIZES,
    Camera,
    IntersectionRenderer,
    Nuisance,
    NuisanceRange,
    VehicleLook,
    cue_classes,
    sample_looks,
)
from inverse_games.rendering._pygame import GLASS  # noqa: E402
from inverse_games.scenarios import Intersection  # noqa: E402

SCENARIO = Intersection()
RENDERER = IntersectionRenderer()
GREY = VehicleLook("car", (200, 200, 200))
BLUE = VehicleLook("car", (40, 90, 220))
RED = VehicleLook("car", (210, 40, 40))
STATE = np.asarray(SCENARIO.approach_state())  # ego at (0.15, -0.42), opponent (-0.08, 0.32)


def _mask(frame, colour, tol=12):
    return np.all(np.abs(frame.astype(int) - np.asarray(colour)) <= tol, axis=-1)


def test_frame_is_not_blank_and_has_the_scene():
    frame = RENDERER.render_state(
        STATE, (GREY, BLUE), NuisanceRange().sample(rng=np.random.default_rng(0))
    )
    assert frame.shape == (224, 224, 3) and frame.dtype == np.uint8
    assert frame.std() > 10
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 1000  # texture, noise, shading
    plain = RENDERER.render_state(STATE, (GREY, BLUE))
    # Without nuisance: grass, asphalt, markings, the two bodies and their windscreens.
    assert len(np.unique(plain.reshape(-1, 3), axis=0)) >= 6


def test_vehicles_sit_where_the_camera_projects_them_and_face_their_heading():
    """The centroid of each car's body pixels is the projection of its position (to a
    pixel), its area is its footprint's, and its windscreen lies ahead of the centroid
    along the heading (the ego faces north, the opponent south)."""
    camera = RENDERER.camera
    k = camera.pixels_per_unit
    poses = RENDERER.poses_of(STATE)
    frame = RENDERER.render(poses, (RED, BLUE))
    glass = _mask(frame, GLASS, tol=6)
    rows, cols = np.nonzero(glass)
    for pose, look in zip(poses, (RED, BLUE), strict=True):
        body = _mask(frame, look.colour)
        r, c = np.nonzero(body)
        expect = camera.to_pixels(pose[None, :2])[0]
        assert abs(c.mean() + 0.5 - expect[0]) < 1.0 and abs(r.mean() + 0.5 - expect[1]) < 1.0
        length, width = VEHICLE_SIZES["car"]
        area = length * width * k * k
        assert 0.5 * area < body.sum() < area  # less the windscreen and blended edges
        near = np.hypot(cols + 0.5 - expect[0], rows + 0.5 - expect[1]) < length * k / 2
        ahead = np.array([math.cos(pose[2]), -math.sin(pose[2])])  # in (column, row)
        offsets = np.stack([cols[near] + 0.5 - expect[0], rows[near] + 0.5 - expect[1]], 1)
        assert near.sum() > 5 and np.all(offsets @ ahead > 0)


def test_camera_projection():
    camera = Camera(size=100, centre=(0.5, 0.0), half_extent=2.0)
    px = camera.to_pixels(np.array([[0.5, 0.0], [2.5, 0.0], [0.5, 2.0]]))
    np.testing.assert_allclose(px, [[50, 50], [100, 50], [50, 0]])
    # A camera shifted onto a point sees it at the centre; rotated by 90 degrees, a point
    # east of the centre appears below it (the world turns clockwise in the image).
    shifted = Nuisance(camera_shift=(1.0, -1.0))
    np.testing.assert_allclose(camera.to_pixels(np.array([[1.5, -1.0]]), shifted), [[50, 50]])
    turned = Nuisance(camera_rotation=math.pi / 2)
    np.testing.assert_allclose(
        camera.to_pixels(np.array([[1.5, 0.0]]), turned), [[50, 75]], atol=1e-9
    )
    assert camera.to_pixels(np.zeros((1, 2)), scale=2).tolist() == [[75.0, 100.0]]


def test_cues_show_in_the_frame():
    """Blue and red cars differ where the opponent is; a truck covers about its larger
    footprint; the colour cue maps intent to colour and the type cue never puts a truck
    on a left turn and puts one on a third of the straight-on episodes."""
    blue = RENDERER.render_state(STATE, (GREY, BLUE))
    red = RENDERER.render_state(STATE, (GREY, RED))
    diff = np.any(blue != red, axis=-1)
    assert diff.sum() > 50
    r, c = np.nonzero(diff)
    opp = RENDERER.camera.to_pixels(STATE[None, 4:6])[0]
    assert abs(c.mean() - opp[0]) < 2 and abs(r.mean() - opp[1]) < 2
    car = _mask(RENDERER.render_state(STATE, (GREY, BLUE)), BLUE.colour).sum()
    truck = _mask(
        RENDERER.render_state(STATE, (GREY, VehicleLook("truck", BLUE.colour))), BLUE.colour
    ).sum()
    (cl, cw), (tl, tw) = VEHICLE_SIZES["car"], VEHICLE_SIZES["truck"]
    assert 1.5 < truck / car < 1.2 * (tl * tw) / (cl * cw)

    rng = np.random.default_rng(1)
    for intent in (0, 1):
        for _ in range(20):
            _, opponent, cls = sample_looks("colour", intent, rng=rng)
            r_, _, b_ = opponent.colour
            assert cls == intent and ((b_ > r_) if intent == 0 else (r_ > b_))
    assert cue_classes("type") == ("car", "truck")
    left = [sample_looks("type", 0, rng=rng)[2] for _ in range(500)]
    straight = np.array([sample_looks("type", 1, rng=rng)[2] for _ in range(3000)])
    assert sum(left) == 0
    assert abs(straight.mean() - 1 / 3) < 3 * math.sqrt(2 / 9 / 3000)


def test_nuisance_is_deterministic_per_seed_and_does_what_it_says():
    rng = np.random.default_rng(3)
    nuisance = NuisanceRange().sample(rng=rng)
    a = RENDERER.render_state(STATE, (GREY, BLUE), nuisance)
    assert np.array_equal(a, RENDERER.render_state(STATE, (GREY, BLUE), nuisance))
    b = RENDERER.render_state(STATE, (GREY, BLUE), NuisanceRange().sample(rng=rng))
    assert not np.array_equal(a, b)
    plain = RENDERER.render_state(STATE, (GREY, BLUE)).astype(float)
    dim = RENDERER.render_state(STATE, (GREY, BLUE), Nuisance(brightness=0.5)).astype(float)
    np.testing.assert_allclose(dim, np.rint(0.5 * plain), atol=0.5 + 1e-9)
    tinted = RENDERER.render_state(STATE, (GREY, BLUE), Nuisance(tint=(0.1, 0.0, 0.0)))
    assert abs(tinted[..., 0].astype(float).mean() - plain[..., 0].mean() - 25.5) < 2


def test_bad_input_is_refused_with_the_problem_named():
    with pytest.raises(ValueError, match=r"poses must have shape \(N, 3\).*\(2, 2\)"):
        RENDERER.render(np.zeros((2, 2)), (GREY, BLUE))
    with pytest.raises(ValueError, match="NaN"):
        RENDERER.render(np.full((2, 3), np.nan), (GREY, BLUE))
    with pytest.raises(ValueError, match="2 poses but 1 looks"):
        RENDERER.render(np.zeros((2, 3)), (GREY,))
    with pytest.raises(ValueError, match=r"state has shape \(8,\), got \(4,\)"):
        RENDERER.render_state(np.zeros(4), (GREY, BLUE))
    with pytest.raises(ValueError, match="colour"):
        VehicleLook("car", (300, 0, 0))
    with pytest.raises(ValueError, match="kind"):
        VehicleLook("bus", (0, 0, 0))
    with pytest.raises(ValueError, match="size"):
        Camera(size=8)
    with pytest.raises(ValueError, match="brightness"):
        Nuisance(brightness=0.0)
    with pytest.raises(ValueError, match="unknown intent cue 'signal'"):
        sample_looks("signal", 0, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="intent must be 0"):
        sample_looks("colour", 2, rng=np.random.default_rng(0))
