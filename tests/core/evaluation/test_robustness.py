"""The robustness suite on tiny random checkpoints and a tiny export written to tmp_path."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from skillformer_core.recordings.dataset import open_dataset
from skillformer_core.errors import ConfigError
from skillformer_core.evaluation.run import evaluate
from skillformer_core.evaluation.metrics import Summary
from skillformer_core.estimator.perturbations import GaussianBlur, paper_suite
from skillformer_core.evaluation.robustness import (
    CLEAN,
    RobustnessResult,
    SuiteCell,
    SuiteModel,
    load_result,
    resolve_perturbations,
    run_suite,
    skill_letters,
)
from skillformer_core.tasks import builtin_task

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from factories import tiny_checkpoint, tiny_export  # noqa: E402

LAMP = builtin_task("lamp_replacement")


@pytest.fixture(scope="module")
def episodes(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    tiny_export(root, episodes=2, ticks=24)
    return open_dataset(root, "test")


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    root = tmp_path_factory.mktemp("ckpts")
    return {
        "memory": tiny_checkpoint(root / "memory", seed=0),
        "no_memory": tiny_checkpoint(root / "no_memory", seed=1, use_memory=False),
    }


@pytest.fixture(scope="module")
def suite(episodes, checkpoints):
    models = [SuiteModel("full", str(checkpoints["memory"])), SuiteModel("w/o events", str(checkpoints["no_memory"]))]
    return run_suite(models, episodes, perturbations=["blur:7", "hflip", "memory_blackout", "event_jitter:5"])


def test_clean_and_perturbed_cells_equal_plain_evaluations(suite, episodes, checkpoints) -> None:
    assert suite.perturbations == (CLEAN, "blur:7", "hflip", "memory_blackout", "event_jitter:5")
    assert suite.task == LAMP.name and suite.episodes == ("lamp_0", "lamp_1")
    for label, key in (("full", "memory"), ("w/o events", "no_memory")):
        for perturbation, name in ((None, CLEAN), (GaussianBlur(7), "blur:7")):
            plain = evaluate(str(checkpoints[key]), episodes, perturbation=perturbation).aggregate
            cell = suite.cell(label, name)
            assert cell.overall["mse"] == plain.overall["mse"]  # the very same numbers, not approximately
            assert cell.overall["delay_ticks"] == plain.overall["delay_ticks"]
            assert cell.mse == {s: plain.per_skill[s]["mse"] for s in LAMP.skill_names}
            assert cell.overall["mse"].count == 2 * LAMP.num_skills
    # The images did change: mirrored frames give a random model different numbers.
    assert suite.cell("full", "hflip").overall["mse"].mean != suite.cell("full", CLEAN).overall["mse"].mean


def test_memory_perturbations_change_nothing_for_a_model_without_memory(suite) -> None:
    clean = suite.cell("w/o events", CLEAN)
    for name in ("memory_blackout", "event_jitter:5"):
        cell = suite.cell("w/o events", name)
        assert cell.mse == clean.mse and cell.overall == clean.overall
        assert all(inc.increase == 0.0 for inc in suite.increases("w/o events", name))


def test_largest_increase_is_the_argmax_over_models_perturbations_and_skills(suite) -> None:
    data = suite.to_dict()
    best = None
    for model in data["cells"]:
        clean = data["cells"][model][CLEAN]["mse"]
        for pert in data["perturbations"][1:]:
            for skill, s in data["cells"][model][pert]["mse"].items():
                candidate = (s["mean"] - clean[skill]["mean"], model, pert, skill)
                best = candidate if best is None or candidate[0] > best[0] else best
    largest = data["largest_increase"]
    assert (largest["increase"], largest["model"], largest["perturbation"], largest["skill"]) == best
    per_cell = data["largest_increase_per_cell"]["full"]["hflip"]
    assert per_cell == suite.largest_increase("full", "hflip").to_dict()
    assert per_cell["increase"] == max(i.increase for i in suite.increases("full", "hflip"))


def test_write_json_markdown_and_radar(suite, tmp_path) -> None:
    written = suite.write(tmp_path / "robust")
    assert sorted(p.name for p in (tmp_path / "robust").iterdir()) == [
        "radar_lamp_replacement.png", "robustness.json", "robustness.md"]
    png = written["radar"].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    again = load_result(tmp_path / "robust")
    assert again.cells == suite.cells and again.models == suite.models and again.largest_increase() == \
        suite.largest_increase()
    md = (tmp_path / "robust" / "robustness.md").read_text()
    assert "| perturbation | full | w/o events |" in md
    clean = suite.cell("full", CLEAN).overall["mse"]
    blur = suite.cell("full", "blur:7").overall["mse"]
    assert f"| clean | {clean.mean * 1e3:.1f} ± {clean.std * 1e3:.1f} |" in md
    assert f"| blur:7 | {blur.mean * 1e3:.1f} ± {blur.std * 1e3:.1f} ({(blur.mean - clean.mean) * 1e3:+.1f}) |" in md
    largest = suite.largest_increase()
    assert largest.skill in md.split("## Overall")[0]  # named in the headline
    assert "| perturbation | reach bulb | grasp bulb | reach lamp socket | align bulb | twist bulb | Overall |" in md
    assert "![robustness radar of lamp_replacement](radar_lamp_replacement.png)" in md


def synthetic(values: dict[str, dict[str, list[float]]]) -> RobustnessResult:
    """A result from per-(model, perturbation) per-skill mean MSEs (raw units), two skills."""
    skills = ("reach bulb", "twist bulb")
    cells = {}
    for model, by_pert in values.items():
        for pert, means in by_pert.items():
            mse = {s: Summary(m, 0.0, 1) for s, m in zip(skills, means)}
            cells[(model, pert)] = SuiteCell(model, pert, mse, {"mse": Summary(float(np.mean(means)), 0.0, 2)},
                                             ("e0",), 0.0)
    models = tuple(values)
    return RobustnessResult("lamp_replacement", skills, models, tuple(values[models[0]]), cells,
                            {m: None for m in models}, "tracker", ("e0",), {})


def test_largest_increase_on_known_numbers_and_radar_marks_it(tmp_path) -> None:
    result = synthetic({
        "A": {CLEAN: [0.001, 0.010], "blur:15": [0.002, 0.030], "hflip": [0.050, 0.011]},
        "B": {CLEAN: [0.001, 0.004], "blur:15": [0.001, 0.040], "hflip": [0.002, 0.004]},
    })
    largest = result.largest_increase()
    assert (largest.model, largest.perturbation, largest.skill) == ("A", "hflip", "reach bulb")
    assert largest.increase == pytest.approx(0.049)
    assert result.largest_increase("B").skill == "twist bulb" and result.largest_increase("B").perturbation == "blur:15"
    assert [r[1:] for r in result.worst_skill_table()[1]] == [["twist bulb +20.0", "twist bulb +36.0"],
                                                               ["reach bulb +49.0", "reach bulb +1.0"]]
    skill_rows = result.skill_table("A")[1]
    assert skill_rows[2] == ["hflip", "**50.0**", "11.0", "30.5"]
    path = result.write(tmp_path)["radar"]
    assert path.read_bytes()[:4] == b"\x89PNG"
    assert "reach bulb (A, hflip): 1.0 -> 50.0 (+49.0)" in result.headline()
    clean_only = synthetic({"A": {CLEAN: [0.001, 0.002]}})
    assert clean_only.largest_increase() is None
    assert clean_only.write(tmp_path / "clean")["radar"].is_file()


def test_skill_letters_are_short_and_unique() -> None:
    assert skill_letters(builtin_task("lamp_replacement").skill_names) == {
        "reach bulb": "RB", "grasp bulb": "G", "reach lamp socket": "RLS", "align bulb": "A", "twist bulb": "T"}
    blind = skill_letters(builtin_task("blind_cube_search").skill_names)
    assert blind["reach box 2"] == "R2" and blind["inspect box 3"] == "I3" and blind["withdraw box 1"] == "W1"
    assert blind["reach puzzle box"] == "R" and blind["insert cube"] == "I"
    for name in ("lamp_replacement", "bottle_capping", "blind_cube_search"):
        letters = skill_letters(builtin_task(name).skill_names)
        assert len(set(letters.values())) == len(letters)
    assert len(set(skill_letters(["a b", "a b 1", "a  b"]).values())) == 3


def test_perturbation_selection() -> None:
    assert [p.label for p in resolve_perturbations(None)] == [p.label for p in paper_suite()]
    assert len(resolve_perturbations(None)) == 19
    assert [p.label for p in resolve_perturbations(["clean", "blur:7", "blur:7.0", "hflip"])] == ["blur:7", "hflip"]
    with pytest.raises(ConfigError, match="unknown perturbation"):
        resolve_perturbations(["warp"])


def test_interrupted_run_leaves_whole_cells_and_resume_reuses_them(episodes, checkpoints, tmp_path) -> None:
    models = [SuiteModel("full", str(checkpoints["memory"]))]
    cache = tmp_path / "cells"
    finished: list[str] = []

    def stop_after_two(cell, reused) -> None:
        finished.append(cell.perturbation)
        if len(finished) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_suite(models, episodes, perturbations=["blur:3", "speed:2"], cache_dir=cache, on_cell=stop_after_two)
    files = sorted(p.name for p in (cache / "full").iterdir())
    assert files == ["blur_3.json", "clean.json"]  # whole files only, no temporaries
    reused: list[tuple[str, bool]] = []
    seen_episodes: list[object] = []
    result = run_suite(models, episodes, perturbations=["blur:3", "speed:2"], cache_dir=cache, resume=True,
                       on_cell=lambda cell, was_reused: reused.append((cell.perturbation, was_reused)),
                       on_episode=lambda m, p, r: seen_episodes.append(r))
    assert reused == [(CLEAN, True), ("blur:3", True), ("speed:2", False)]
    assert len(seen_episodes) == 6 and seen_episodes[:4] == [None] * 4
    plain = evaluate(str(checkpoints["memory"]), episodes).aggregate.overall
    assert result.cell("full", CLEAN).overall == {m: plain[m] for m in ("mse", "delay_ticks", "pearson_r")}
    # Different episodes: the stored cells do not apply.
    again: list[bool] = []
    run_suite(models, episodes[:1], perturbations=["blur:3"], cache_dir=cache, resume=True,
              on_cell=lambda cell, was_reused: again.append(was_reused))
    assert again == [False, False]
    # A changed task file (here the tracker's successor evidence): evaluated again, not reused.
    changed = replace(builtin_task("lamp_replacement"), successor_evidence=0.9, successor_ticks=2)
    again.clear()
    run_suite(models, episodes[:1], task=changed, perturbations=["blur:3"], cache_dir=cache, resume=True,
              on_cell=lambda cell, was_reused: again.append(was_reused))
    assert again == [False, False]


def test_refusals(episodes, checkpoints) -> None:
    model = SuiteModel("full", str(checkpoints["memory"]))
    with pytest.raises(ConfigError, match="distinct"):
        run_suite([model, model], episodes, perturbations=[])
    with pytest.raises(ConfigError, match="label"):
        SuiteModel(" ", "x")
    with pytest.raises(ConfigError, match="at least one model"):
        run_suite([], episodes)
