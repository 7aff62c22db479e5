"""The clone-fits experiment (experiments/clone_fits.py): variants over a base recipe, one cell per variant and
seed, a fresh clone fitted on the data in each, a report of every clone's returns; bad configs are named."""

from __future__ import annotations

import io

import numpy as np
import pytest

from cheetah_jax.config import ConfigError
from cheetah_jax.experiments import clone_fits
from cheetah_jax.rl.bc import Demos


@pytest.fixture
def data_file(tmp_path):
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((60, 17)).astype(np.float32)
    data = Demos(obs, rng.uniform(-1, 1, (60, 6)).astype(np.float32), np.ones(60, np.float32), obs,
                 np.arange(60) % 30 == 29)
    path = tmp_path / "dagger.npz"
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **data._asdict())
    path.write_bytes(buffer.getvalue())
    return path


def _raw(data_file, **section) -> dict:
    return {"experiment": {"kind": "clone_fits", "name": "fits"},
            "clone_fits": {"data": str(data_file), "env": "halfcheetah", "seeds": [0, 1], "eval_episodes": 3,
                           "bc": {"epochs": 2},
                           "variant": [{"name": "plain"}, {"name": "noisy", "bc": {"obs_noise": 0.1}},
                                       {"name": "stopped", "bc": {"holdout": 0.2, "patience": 3}},
                                       {"name": "wide", "learner": ["run.net_arch=[24, 24]"]}],
                           **section}}


def test_every_variant_and_seed_is_a_cell_with_its_recipe_over_the_base(data_file):
    cfg = clone_fits.load(_raw(data_file), quick=False)
    cells = clone_fits.build_cells(cfg)
    assert [c.key for c in cells] == ["plain_s0", "plain_s1", "noisy_s0", "noisy_s1", "stopped_s0", "stopped_s1",
                                      "wide_s0", "wide_s1"]
    assert cells[6].payload["train_sets"] == ["run.env='halfcheetah'", "run.net_arch=[24, 24]"]
    noisy = cells[3].payload["bc"]
    assert noisy["obs_noise"] == 0.1 and noisy["epochs"] == 2 and noisy["seed"] == 1 and noisy["critic"] is False
    quick = clone_fits.build_cells(clone_fits.load(_raw(data_file), quick=True))
    assert [c.key for c in quick] == ["plain_s0", "noisy_s0", "stopped_s0", "wide_s0"]
    assert quick[0].payload["bc"]["epochs"] == 1


@pytest.mark.parametrize("change, message", [
    ({"data": "missing.npz"}, "clone_fits data 'missing.npz' does not exist"),
    ({"variant": []}, "clone_fits.variant is empty"),
    ({"variant": [{"name": "a"}, {"name": "a"}]}, "must be distinct"),
    ({"variant": [{"name": "a", "bc": {"obs_nois": 0.1}}]}, "unknown key 'clone_fits.variant.a.bc.obs_nois'"),
    ({"variant": [{"name": "a", "bc": {"obs_noise": -1.0}}]}, "bc.obs_noise = -1.0"),
    ({"variant": [{"name": "a", "bc": {"patience": 3}}]}, "bc.patience = 3 stops on held-out steps"),
    ({"variant": [{"name": "a", "learner": ["run.net_arc=[8]"]}]},
     "clone_fits.variant.a.learner: .*run.net_arc"),
    ({"seeds": []}, "clone_fits.seeds"),
    ({"eval_steps": 0}, "clone_fits.eval_steps = 0"),
])
def test_bad_clone_fits_configs_are_named(data_file, change, message):
    raw = _raw(data_file)
    raw["clone_fits"].update(change)
    with pytest.raises(ConfigError, match=message):
        clone_fits.load(raw, quick=False)


def test_extra_data_adds_only_the_segments_not_in_already(data_file, tmp_path):
    from cheetah_jax.rl.dagger_run import load_data

    data = load_data(data_file)  # two segments of 30
    rng = np.random.default_rng(1)
    obs = rng.standard_normal((20, 17)).astype(np.float32)
    new = Demos(obs, rng.uniform(-1, 1, (20, 6)).astype(np.float32), np.zeros(20, np.float32), obs,
                np.arange(20) == 19)
    more = Demos(*(np.concatenate([a[:30], b]) for a, b in zip(data, new)))  # the first segment again, then a new one
    merged = clone_fits.with_new_segments(data, more)
    assert len(merged.rewards) == 80
    np.testing.assert_array_equal(merged.obs[60:], obs)
    assert np.flatnonzero(merged.ends).tolist() == [29, 59, 79]
    with pytest.raises(ConfigError, match="clone_fits data 'nope.npz' does not exist"):
        clone_fits.load(_raw(data_file, extra_data=["nope.npz"]), quick=False)


def test_a_cell_fits_a_fresh_clone_and_the_report_shows_every_clone(data_file, tmp_path, monkeypatch):
    cfg = clone_fits.load(_raw(data_file), quick=True)
    driven = []

    def fake_evaluator(params):  # the Brax rollout is DAgger's (tested there); here: which clone it is handed
        driven.append(params)
        return np.full((2, 4), float(len(driven)))  # quick: 2 episodes

    monkeypatch.setitem(clone_fits._EVALUATORS, ("halfcheetah", 2, 20, 12345), fake_evaluator)
    results = {c.key: clone_fits.fit_and_drive(tmp_path, c) for c in clone_fits.build_cells(cfg)}
    assert results["plain_s0"]["returns"] == [4.0] * 2 and results["noisy_s0"]["mean_return"] == 8.0
    assert results["plain_s0"]["data_steps"] == 60 and 0.0 < results["plain_s0"]["train_mse"] < 2.0
    assert not np.allclose(driven[0]["w"][0], driven[1]["w"][0])  # the noise changed the fit
    assert results["plain_s0"]["held_out_mse"] is None and results["plain_s0"]["epoch_kept"] == 1
    stopped = results["stopped_s0"]
    assert len(stopped["held_out_curve"]) == 1 and stopped["held_out_mse"] == stopped["held_out_curve"][0]
    rows = clone_fits.summary_rows(cfg, results)
    assert [r["mean"] for r in rows] == [4.0, 8.0, 12.0, 16.0] and rows[1]["worst_episode"] == 8.0
    text = clone_fits.readme(cfg, rows)
    assert "| noisy | obs_noise = 0.1 | 8 |" in text and "| wide | run.net_arch=[24, 24] | 16 |" in text
    assert f"({stopped['held_out_mse']:.3f}) | 1 |" in text
    pooled = clone_fits.load(_raw(data_file, extra_data=[str(data_file)]), quick=True)
    assert f"(first 200 steps) + `{data_file}`, one per variant" in clone_fits.readme(pooled, rows)
    assert clone_fits.plot(cfg, results, tmp_path / "fits.png").is_file()
