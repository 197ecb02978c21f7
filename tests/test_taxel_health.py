"""Dead and hot taxels found in a run's own images, and their contacts left out of the fit."""

from __future__ import annotations

import numpy as np
import pytest

from tactcal.perception.tactile import taxel_centres
from tactcal.perception.taxel_health import MIN_FRAMES, TaxelHealth
from tactcal.profile import load_sensor

SP = load_sensor("myrmex16")


def _blob(x: float, y: float, force_units: float = 2000.0, sigma: float = 0.004) -> np.ndarray:
    xs, ys = taxel_centres(SP)
    g = np.exp(-((xs - x) ** 2 + (ys - y) ** 2) / (2 * sigma**2))
    return force_units * g / g.sum()


def _sweep(health: TaxelHealth, dead=(), hot=(), gain: np.ndarray | None = None) -> None:
    """A blob slid over the whole pad in a raster, as EP1/EP2 slides cover it."""
    half = 0.035
    for y in np.linspace(-half, half, 50):
        for x in np.linspace(-half, half, 50):
            img = _blob(x, y) * (1.0 if gain is None else gain)
            for r, c in dead:
                img[r, c] = 0.0
            for r, c in hot:
                img[r, c] = min(15.0 * img[r, c], 4095.0)
            health.add(img)


def test_a_healthy_pad_has_no_faulty_taxel() -> None:
    health = TaxelHealth(SP)
    rng = np.random.default_rng(3)
    _sweep(health, gain=rng.normal(1.0, 0.1, (16, 16)))  # the fixed-pattern gain of a pad
    assert health.judged == 256 and health.faulty() == []


def test_dead_and_hot_taxels_are_named_and_their_neighbours_are_not() -> None:
    health = TaxelHealth(SP)
    dead, hot = [(5, 6), (5, 7), (12, 3)], [(9, 10)]  # two dead side by side: neighbours
    _sweep(health, dead=dead, hot=hot)
    found = {(f.row, f.col): f.kind for f in health.faulty()}
    assert found == {**{rc: "dead" for rc in dead}, **{rc: "hot" for rc in hot}}


def test_a_hot_taxel_on_the_edge_is_found_and_its_neighbours_are_not_called_dead() -> None:
    # the slides keep 7.5 mm inside the edge row's centres: the hot taxel's neighbours are
    # rarely pressed together, and its neighbours along the edge, with it as one of their
    # three, read a fifth of their neighbours' median
    health = TaxelHealth(SP)
    half = 0.030
    for y in np.linspace(-half, half, 40):
        for x in np.linspace(-half, half, 40):
            img = _blob(x, y)
            img[0, 10] = min(15.0 * img[0, 10], 4095.0)
            health.add(img)
    assert [(f.row, f.col, f.kind) for f in health.faulty()] == [(0, 10, "hot")]


def test_a_taxel_is_judged_only_once_its_neighbours_were_pressed_often() -> None:
    health = TaxelHealth(SP)
    img = _blob(0.0, 0.0)
    img[7, 7] = 0.0
    for _ in range(MIN_FRAMES - 1):
        health.add(img)
    assert health.faulty() == []
    health.add(img)
    assert [(f.row, f.col, f.kind) for f in health.faulty()] == [(7, 7, "dead")]


@pytest.mark.parametrize("seed", [19])
def test_harsh_dead_taxels_are_found_left_out_and_said(seed: int) -> None:
    """The harsh world's faulty taxels: every one named is one the world drew (no false
    alarm), the contacts near them are left out, and the frame says so."""
    from conftest import simulate

    result, world = simulate(seed, noise="harsh:taxels")
    drawn = world.truth()["harsh"]["taxels"]
    named = [w for w in result.warnings if "looks dead" in w or "looks hot" in w]
    assert named and "left out of the fit" in named[0], result.warnings
    listed = {(int(t.split("row ")[1].split(",")[0]), int(t.split("column ")[1].split(" ")[0]))
              for t in named[0].split("; ")}
    assert listed <= {tuple(rc) for rc in drawn["dead"] + drawn["hot"]}
    err = np.linalg.norm(result.frame.T[:3, 3] - world.e_T_s[:3, 3])
    assert err < 0.5e-3
