"""The verdict rule: its false-call rate measured on simulated agents that learn alike, at the
spreads of the committed runs (seeds that split between solving and failing included), per
comparison and over a claim's family of comparisons; and the rest of the claims' rules."""
from __future__ import annotations

import pathlib

import numpy as np
import pytest

from elsllm_rl.experiments import claims
from elsllm_rl.experiments.report import read_finals

ROOT = pathlib.Path(__file__).resolve().parents[2]
FIG6 = ROOT / "docs" / "results" / "reproduce_cpu" / "fig6"


def _cells() -> list[np.ndarray]:
    """The final returns of every committed Figure 6 cell (the spreads the rule meets), with a
    bimodal cell of seeds that solve (0.9) or fail (0.0) half the time beside them."""
    cells = [np.asarray(v) for v in read_finals(FIG6).values() if len(v) >= 3]
    assert len(cells) >= 20, "the committed Figure 6 runs are the spreads this test simulates"
    return [*cells, np.array([0.0, 0.9, 0.0, 0.9, 0.9, 0.0])]


def _identical(rng, cell: np.ndarray, seeds: int) -> tuple[list[float], list[float]]:
    """Two agents that learn alike: both draw their seeds' returns from the same cell (with a
    little noise, as a new seed would differ)."""
    draw = lambda: list(np.clip(rng.choice(cell, seeds) + rng.normal(0, 0.01, seeds), -1, 1))
    return draw(), draw()


@pytest.mark.parametrize("seeds", [5, 10])
def test_two_agents_that_learn_alike_are_called_apart_at_most_five_percent_of_the_time(seeds):
    rng = np.random.default_rng(0)
    cells = _cells()
    trials = 600 if seeds == 5 else 150
    calls = 0
    for i in range(trials):
        a, b = _identical(rng, cells[i % len(cells)], seeds)
        calls += claims.compare(a, b).verdict in ("ahead", "behind")
    # the test is exact: the rate is at most 5% (and at most 5% plus 2.5 standard errors here)
    assert calls / trials <= 0.05 + 2.5 * np.sqrt(0.05 * 0.95 / trials), calls / trials


def test_a_claims_family_of_comparisons_holds_five_percent_too():
    """Figure 6's claim: ELSLLM against 3 baselines on 7 tasks, every one learning alike."""
    rng = np.random.default_rng(1)
    cells = _cells()
    families, any_call, single = 150, 0, 0
    for f in range(families):
        family = {}
        for t in range(7):
            cell = cells[(f * 7 + t) % len(cells)]
            for o in range(3):
                family[(t, o)] = claims.compare(*_identical(rng, cell, 5))
        single += sum(c.verdict in ("ahead", "behind") for c in family.values())
        any_call += any(c.verdict in ("ahead", "behind") for c in claims.in_family(family).values())
    assert any_call / families <= 0.05 + 2.5 * np.sqrt(0.05 * 0.95 / families), any_call / families
    assert single > any_call  # uncorrected, the family would call something far more often


def test_a_real_difference_is_found_and_level_says_what_it_could_have_found():
    rng = np.random.default_rng(2)
    a = list(0.9 + rng.normal(0, 0.02, 10))
    b = list(0.6 + rng.normal(0, 0.02, 10))
    c = claims.compare(a, b)
    assert c.verdict == "ahead" and c.p < 0.01 and c.detectable < 0.3
    level = claims.compare(list(0.6 + rng.normal(0, 0.1, 5)), list(0.6 + rng.normal(0, 0.1, 5)))
    assert level.verdict == "level" and 0.1 < level.detectable < 0.5  # "level within ±X": X at this spread and n
    assert claims.compare(a[:3], b[:3]).verdict == "too few seeds"
    assert claims.compare(a, b, curve="rising").verdict == "still rising"
    assert claims.compare(a, b, curve="falling").verdict == "fell late"
    # ahead by the fourth decimal is level: below the practical margin however small the spread
    assert claims.compare([0.9631, 0.9632, 0.9633, 0.9631, 0.9632], [0.9621] * 5).verdict == "level"


def test_a_plateau_is_a_rise_within_noise_of_zero():
    assert claims.plateaued([0.002, -0.003, 0.001, 0.0, 0.004])
    assert not claims.plateaued([0.12, 0.08, 0.15, 0.1, 0.2])
    assert claims.plateaued([0.15, -0.15, 0.1, -0.1, 0.0])  # noisy, not rising beyond its own noise
    assert not claims.plateaued([])


def test_one_seed_still_climbing_keeps_its_cell_rising():
    # ELSLLM's DoorKey-6x6 at 3 seeds: seed 0 found the task late (+0.55), within 2 SE of zero
    assert not claims.plateaued([0.549, 0.0, -0.004])
    # PPO's KeyCorridorS3R1: a collapsed seed (-0.95) does not average away a climbing one (+0.48)
    assert not claims.plateaued([0.477, -0.946, 0.0, 0.001, -0.002, 0.0, 0.003, 0.0, 0.001, 0.002])
    assert claims.plateaued([0.19, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # below the bound: the mean decides
    # the bound scales with the task's success threshold: Procgen's 5 gives 1.25
    assert claims.climb_bound(5.0) == 1.25
    assert claims.plateaued([1.0, -1.0, 0.5], climb=claims.climb_bound(5.0))
    assert not claims.plateaued([1.0, -1.0, 0.5])


def test_a_seed_that_collapsed_late_keeps_its_cell_from_plateauing():
    # PPO's KeyCorridorS3R1 seed 2 fell to 0 after an update with KL 0.54 (-0.95 late)
    rises = [-0.946, 0.0, 0.001, -0.002, 0.0, 0.003, 0.0]
    assert not claims.plateaued(rises) and claims.curves(rises) == "falling"
    assert claims.curves([-0.05, -0.06, -0.04, -0.05, -0.055]) == "falling"  # the mean fell beyond its noise
    assert claims.plateaued([-0.19, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # within the bound: the mean decides
    # one seed still climbing outweighs another's collapse: the cell is rising
    assert claims.curves([0.477, -0.946, 0.0, 0.001]) == "rising"
    assert claims.settled_together("plateaued", "falling") == "falling"
    assert claims.settled_together("falling", "rising") == "rising"
    assert claims.settled_together("unknown", "plateaued") == "plateaued"


def test_the_claims_read_their_families_verdicts():
    assert claims.best_or_on_par({"t": {"a": "level", "b": "ahead"}}, ["t"], ["a", "b"])[0] == "holds"
    assert claims.best_or_on_par({"t": {"a": "behind", "b": "ahead"}}, ["t"], ["a", "b"]) == ("does not hold", ["t"])
    assert claims.best_or_on_par({"t": {"a": "too few seeds", "b": "ahead"}}, ["t"], ["a", "b"])[0].startswith(
        "inconclusive at this budget (no task has enough seeds")
    assert claims.helm_inferior([], 7, ran=True) == "inconclusive at this budget (no comparison decided yet)"
    assert claims.helm_inferior(["level"], 7) == "inconclusive at this budget (1 of 7 tasks decided)"
    assert claims.best_or_on_par({"t": {"a": "level"}, "u": {"a": "too few seeds"}}, ["t", "u"], ["a"])[0] == (
        "inconclusive at this budget (1 of 2 tasks decided)")
    assert claims.dtqn_reproduced({"DoorKey-5x5": 0.143}, {"DoorKey-5x5": 0.94}) == "not reproduced; claim not tested"


def test_table2_needs_each_agents_seeds_to_show_the_lowest_error():
    low = [0.0004, 0.0005, 0.0006, 0.0004, 0.0005]
    high = [0.01, 0.02, 0.015, 0.012, 0.018]
    assert claims.lowest_first({"a": high, "b": high, "best": low}, ["a", "b", "best"], "best") == "holds"
    assert claims.lowest_first({"a": low[:3], "best": low[:3]}, ["a", "best"], "best").endswith("(too few seeds)")
    assert claims.lowest_first({"best": low}, ["a", "best"], "best").endswith("(not run)")
    assert claims.lowest_first({"a": [x / 10 for x in low], "best": low}, ["a", "best"], "best") == "does not hold"


def test_a_family_too_large_for_its_seeds_says_how_many_it_needs_instead_of_level():
    rng = np.random.default_rng(0)
    five = {t: claims.compare(list(rng.normal(0.9, 0.02, 5)), list(rng.normal(0.1, 0.02, 5))) for t in range(21)}
    assert all(c.verdict == "ahead" for c in five.values())  # alone, each is a call
    family = claims.in_family(five)
    assert {c.verdict for c in family.values()} == {"too few seeds"}  # 2/252 x 21 > 0.05: none can be
    assert family[0].needed == claims.seeds_for_family(21) == 6 and family[0].family == 21
    six = {t: claims.compare(list(rng.normal(0.9, 0.02, 6)), list(rng.normal(0.1, 0.02, 6))) for t in range(21)}
    assert {c.verdict for c in claims.in_family(six).values()} == {"ahead"}
    # level reads the difference found at Holm's strictest level: wider than alone
    alone = claims.compare(list(rng.normal(0.5, 0.2, 7)), list(rng.normal(0.5, 0.2, 7)))
    fam = claims.in_family({t: alone for t in range(4)})[0]
    assert fam.verdict == "level" and fam.detectable > alone.detectable and fam.family == 4
