"""Tolerance analysis (evocad.app.tolerance): determinism across workers and a real Dask cluster, the
zero-spread identity, percentiles, the perturbation models, fold sensitivity, outputs and bad input."""

from __future__ import annotations

import json
import math
import socket
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from evocad import FoldJoint, ParameterError, ProfileError, load_design, simulate, solve_layout
from evocad.metrics import shape_error
from evocad.app.tolerance import (ToleranceSpec, draw, elements, exact_spreads, fold_sensitivity, fold_sensitivity_detail,
                              perturbed_layout, spec_for, tolerance, tolerance_json, write_tolerance)
from evocad.app.tolerance.perturb import Perturbation, perturbed_profile, ring_extension
from evocad.app.tolerance.run import activation_times

ROOT = Path(__file__).resolve().parents[1]

# a 3 x 3 conformal dome: fold joints and linear stretch stacks (the small grid of these tests)
DOME = {"name": "dome3", "target": {"surface": "(x*x + y*y)/60"}, "grid": {"size": [36.0, 36.0], "cells": [3, 3]},
        "alignment": {"method": "conformal"}}


@pytest.fixture(scope="module")
def dome():
    return solve_layout(load_design(DOME))


@pytest.fixture(scope="module")
def hexagon():
    return solve_layout(load_design(ROOT / "models" / "hexagon.toml"))


def _numbers(res) -> list:
    return [(s.index, s.error["rms_mm"], s.error["max_mm"], s.positions.tobytes()) for s in res.samples]


# --------------------------------------------------------------------------------------------------
# determinism
# --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dome_run_1(dome):
    return tolerance(dome, samples=6, seed=11, workers=1)


def test_same_seed_gives_identical_numbers_on_1_and_2_workers(dome, dome_run_1):
    two = tolerance(dome, samples=6, seed=11, workers=2)
    assert _numbers(dome_run_1) == _numbers(two)
    assert dome_run_1.dominating == two.dominating
    assert dome_run_1.nominal == two.nominal
    assert [d.vector().tolist() for d in dome_run_1.draws] == [d.vector().tolist() for d in two.draws]
    # and something did vary: the samples differ from one another and from the nominal
    rms = dome_run_1.rms
    assert len(set(rms.tolist())) > 1 and np.any(rms != dome_run_1.nominal["rms_mm"])
    other = tolerance(dome, samples=6, seed=12, workers=1)
    assert _numbers(other) != _numbers(dome_run_1)


def test_zero_spreads_reproduce_the_nominal_error_exactly(dome):
    spec = exact_spreads(spec_for(dome.profile))
    assert spec.is_exact
    res = tolerance(dome, samples=3, seed=5, workers=2, spreads=spec)
    for s in res.samples:
        assert s.error == res.nominal
        assert np.array_equal(s.positions, res.nominal_positions)
    pct = res.percentiles()
    assert pct["rms_mm"] == {"p50": res.nominal["rms_mm"], "p95": res.nominal["rms_mm"], "max": res.nominal["rms_mm"]}
    assert res.dominating == []  # nothing varied, nothing dominates


def test_nominal_is_the_full_activation_simulation(dome, dome_run_1):
    """The nominal error is what `evocad simulate` reports for the final (fully activated) frame."""
    traj = simulate(dome)
    assert dome_run_1.nominal["rms_mm"] == pytest.approx(traj.metrics["final"]["rms_mm"], abs=1e-6)
    t = activation_times(dome.profile, 4)
    assert len(t) == 4 and dome.profile.kinetics.fraction(t[-1]) == 1.0
    assert dome.profile.kinetics.fraction(t[0]) == pytest.approx(0.25)


def test_percentiles_are_ordered_and_match_the_samples(dome_run_1):
    pct = dome_run_1.percentiles()
    for key, v in pct.items():
        assert v["p50"] <= v["p95"] <= v["max"], key
        vals = [s.error[key] for s in dome_run_1.samples]
        assert v["max"] == max(vals)
        assert v["p50"] == pytest.approx(float(np.median(vals)))
    diag = dome_run_1.nominal["diag_mm"]
    assert pct["rms_pct_diag"]["p95"] == pytest.approx(100 * pct["rms_mm"]["p95"] / diag)
    for s in dome_run_1.samples:  # each sample's error is shape_error of its registered points
        again = shape_error(s.positions, dome_run_1.target, register=False)
        assert again["rms_mm"] == pytest.approx(s.error["rms_mm"], abs=1e-9)


# --------------------------------------------------------------------------------------------------
# draws and perturbation models
# --------------------------------------------------------------------------------------------------


def test_draws_follow_the_profile_distribution(dome):
    spec = spec_for(dome.profile)
    assert spec.voxel_offsets == (-1, 0, 1) and spec.gap_probabilities == (0.25, 0.5, 0.25)
    d = [draw(spec, 200, 50, 3, i) for i in range(40)]
    gaps = np.array([p.gap_offsets for p in d]).ravel()
    assert set(gaps.tolist()) == {-1, 0, 1}
    assert np.mean(gaps == 0) == pytest.approx(0.5, abs=0.03)
    assert np.mean(gaps == 1) == pytest.approx(0.25, abs=0.03)
    mods = np.array([p.rigid_modulus for p in d])
    assert np.all(np.abs(mods) <= spec.truncate_sd * spec.modulus_relative_sd)
    assert 0.05 < mods.std() < 0.12
    assert draw(spec, 5, 2, 3, 7) == draw(spec, 5, 2, 3, 7)  # a sample's draw is a function of (seed, index)
    one_sided = spec.with_overrides({"gap_probabilities": [0, 0, 1]})
    assert set(draw(one_sided, 30, 0, 1, 0).gap_offsets) == {1}


def test_a_wider_gap_folds_further_through_the_calibration(dome):
    j = next(j for j in dome.joints if j.kind == "fold" and j.primitive is not None)
    k = [e.id for e in elements(dome) if e.kind == "fold_gap"].index(j.id)
    nl = sum(1 for e in elements(dome) if e.kind == "linear_layer")
    offs = [0] * sum(1 for e in elements(dome) if e.kind == "fold_gap")
    offs[k] = 1
    s = perturbed_layout(dome, Perturbation(0, tuple(offs), (0,) * nl))
    new = next(x for x in s.joints if x.id == j.id)
    pr = j.primitive
    direct = FoldJoint(pr["gap_mm"] + dome.profile.printer.xy_resolution, pr["stopper_diameter_mm"], gaps=pr["gaps"],
                       column=pr["column"], lever=pr.get("lever_mm", 0.0), lever_offset=pr.get("lever_offset_mm", 0.0),
                       profile=dome.profile)
    assert new.fold_realized == pytest.approx(direct.stop_fold, abs=1e-12) and new.fold_realized > j.fold_realized
    assert new.primitive["gap_mm"] == pytest.approx(direct.gap) and new.primitive["offset_mm"] == pytest.approx(direct.offset)
    assert j.primitive["gap_mm"] == pr["gap_mm"]  # the nominal layout is not touched
    unchanged = [x for x, y in zip(dome.joints, s.joints) if x.id != j.id]
    assert all(a is b for a, b in zip(unchanged, [y for y in s.joints if y.id != j.id]))


def test_a_one_voxel_gap_printed_at_zero_fuses_the_joint(hexagon):
    prof = hexagon.profile
    voxel = prof.printer.xy_resolution
    j = hexagon.joints[0]
    one = replace(j, primitive={**j.primitive, "gap_mm": voxel})
    lay = replace(hexagon, joints=[one] + hexagon.joints[1:])
    s = perturbed_layout(lay, Perturbation(0, (-1, 0, 0, 0, 0), ()))
    assert s.joints[0].fold_realized == j.fold_printed == 0.0
    assert s.joints[0].primitive["tolerance_state"] == "fused" and s.joints[0].primitive["gap_mm"] == 0.0
    assert simulate(s, frames=2).metrics["converged"]


def test_linear_layers_and_materials_change_the_extension(dome):
    prof = dome.profile
    voxel = prof.printer.xy_resolution
    ng = sum(1 for e in elements(dome) if e.kind == "fold_gap")
    st = [j for j in dome.joints if j.kind == "stretch" and j.primitive is not None]
    assert st and all(j.primitive["kind"] == "linear" for j in st)
    s = perturbed_layout(dome, Perturbation(0, (0,) * ng, (1,) + (0,) * (len(st) - 1), swelling=0.1))
    a, b = st[0], next(x for x in s.joints if x.id == st[0].id)
    n, dry = a.primitive["layers"], prof.linear.layer_dry
    assert b.extension_realized == pytest.approx(a.extension_realized * 1.1 * (dry + voxel) / dry, rel=1e-12)
    assert b.printed_length == a.printed_length  # the material boundary moves, the length stays
    assert b.primitive["rigid_thickness_mm"] == pytest.approx(a.primitive["rigid_thickness_mm"] - n * voxel / (n + 1))
    other = next(x for x in s.joints if x.id == st[1].id)
    assert other.extension_realized == pytest.approx(st[1].extension_realized * 1.1, rel=1e-12)
    p2 = s.profile
    assert p2 is not prof and prof.linear.step == pytest.approx(0.432)
    assert p2.linear.step == pytest.approx(1.1 * prof.linear.step)
    assert p2.materials["expanding"].swelling_volume_ratio - 1 == pytest.approx(1.1 * (prof.materials["expanding"].swelling_volume_ratio - 1))


def test_material_moduli_are_scaled_in_a_profile_copy(profile):
    p = perturbed_profile(profile, Perturbation(0, (), (), rigid_modulus=0.1, expanding_modulus=-0.2))
    assert p.materials["rigid"].youngs_modulus == pytest.approx(2200.0)
    assert p.materials["expanding"].youngs_modulus == pytest.approx(32.0)
    assert p.materials["expanding"].youngs_modulus_swollen == pytest.approx(4.0)
    assert profile.materials["rigid"].youngs_modulus == 2000.0
    assert perturbed_profile(profile, Perturbation(0, (), ())) is profile


def test_ring_opens_fully_when_its_bilayer_can_and_partly_when_not(profile):
    from evocad import RingStretch

    r = RingStretch.for_extension(4.5, profile)
    assert ring_extension(r.radius, r.t_expanding, r.t_rigid, profile) == pytest.approx(r.extension, abs=1e-12)
    k = profile.timoshenko_curvature(r.t_expanding, r.t_rigid)
    # a ring too tight for its bilayer (k R = 1/2) opens only to the chord of an arc of curvature 1/R - k
    small = 0.5 / k
    e = ring_extension(small, r.t_expanding, r.t_rigid, profile)
    c = 1 / small - k
    assert e == pytest.approx(2 * math.sin(math.pi * small * c / 2) / c - 2 * small)
    assert 0 < e < (math.pi - 2) * small
    assert ring_extension(r.radius, 0.0, r.t_rigid + r.t_expanding, profile) == 0.0


# --------------------------------------------------------------------------------------------------
# fold sensitivity
# --------------------------------------------------------------------------------------------------


def test_fold_sensitivity_matches_a_direct_fold_joint_computation(dome):
    sens = fold_sensitivity(dome)
    detail = fold_sensitivity_detail(dome)
    folds = [j for j in dome.joints if j.kind == "fold" and j.primitive is not None]
    assert set(sens) == {j.id for j in folds}
    voxel = dome.profile.printer.xy_resolution
    for j in folds[:6]:
        pr = j.primitive

        def stop(g: float) -> float:
            if g <= 1e-9:
                return 0.0
            return FoldJoint(g, pr["stopper_diameter_mm"], gaps=pr["gaps"], column=pr["column"],
                             lever=pr.get("lever_mm", 0.0), lever_offset=pr.get("lever_offset_mm", 0.0),
                             profile=dome.profile).stop_fold

        g = pr["gap_mm"]
        minus, plus = stop(g - voxel) - stop(g), stop(g + voxel) - stop(g)
        assert detail[j.id] == pytest.approx((minus, plus), abs=1e-9)
        assert sens[j.id] == pytest.approx(max(abs(minus), abs(plus)), abs=1e-9)
        assert sens[j.id] > 0
        assert stop(g) == pytest.approx(j.fold_realized, abs=1e-9)


# --------------------------------------------------------------------------------------------------
# outputs
# --------------------------------------------------------------------------------------------------


def test_outputs_are_strict_json_and_a_png(dome, dome_run_1, tmp_path):
    files = write_tolerance(dome_run_1, dome, tmp_path / "out")
    assert sorted(f.name for f in files) == ["dome3.tolerance.json", "dome3.tolerance.png"]
    doc = json.loads((tmp_path / "out" / "dome3.tolerance.json").read_text(),
                     parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert doc["format"] == "evocad-tolerance" and doc["version"] == 1
    assert doc["settings"]["samples"] == 6 and doc["settings"]["seed"] == 11
    assert doc["nominal"]["rms_mm"] == dome_run_1.nominal["rms_mm"]
    assert doc["percentiles"] == dome_run_1.percentiles()
    assert len(doc["samples"]) == 6 and len(doc["per_node"]["p95_mm"]) == len(dome.target_points)
    assert len(doc["samples"][0]["gap_offsets_voxels"]) == doc["elements"]["fold_gaps"] == 48
    assert doc["elements"]["linear_layers"] == 16 and doc["elements"]["materials"] == 3
    top = doc["dominating"]["top"]
    assert 0 < len(top) <= 10 and all(t["unit"] in ("voxel", "relative") for t in top)
    assert [t["contribution_mm"] for t in top] == sorted((t["contribution_mm"] for t in top), reverse=True)
    assert all("one_at_a_time_mm_per_unit" in t for t in top)
    assert 0 < doc["dominating"]["noise_floor_correlation"] <= 1
    png = (tmp_path / "out" / "dome3.tolerance.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert tolerance_json(dome_run_1) == doc


def test_a_failing_render_writes_nothing(dome, dome_run_1, tmp_path, monkeypatch):
    import evocad.app.tolerance.report as report
    from evocad.errors import ExportError

    def boom(*a, **k):
        raise ExportError("cannot render: test")

    monkeypatch.setattr(report, "render_tolerance", boom)
    with pytest.raises(ExportError):
        report.write_tolerance(dome_run_1, dome, tmp_path / "out")
    assert not (tmp_path / "out").exists() and list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("kwargs, words", [
    ({"samples": 0}, "samples=0 is invalid: must be an integer >= 1"),
    ({"samples": 2.5}, "samples=2.5 is invalid"),
    ({"workers": 0}, "workers=0 is invalid: must be an integer >= 1"),
    ({"seed": -1}, "seed=-1 is invalid: must be an integer >= 0"),
    ({"scheduler": "not an address"}, "must be a Dask scheduler address"),
    ({"scheduler": "http://host:8786"}, "must be a Dask scheduler address"),
    ({"scheduler": "tcp://host:99999"}, "must be a Dask scheduler address"),
    ({"activation_steps": 0}, "activation_steps=0 is invalid"),
    ({"spreads": {"gap_probabilities": [0.5, 0.5, 0.5]}}, "spreads.gap_probabilities: must be probabilities"),
    ({"spreads": {"modulus_relative_sd": 0.6}}, "spreads.modulus_relative_sd"),
    ({"spreads": {"voxel_offset": [0]}}, "spreads.voxel_offset: unknown key"),
])
def test_bad_arguments_give_one_line_errors(hexagon, kwargs, words):
    with pytest.raises((ParameterError, ProfileError)) as e:
        tolerance(hexagon, **{"samples": 2, "workers": 1, **kwargs})
    msg = str(e.value)
    assert words in msg and "\n" not in msg


def test_an_unreachable_scheduler_is_a_one_line_error(hexagon, monkeypatch):
    import evocad.app.tolerance.run as run

    monkeypatch.setattr(run, "CONNECT_TIMEOUT_S", 2.0)
    addr = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(ParameterError) as e:
        tolerance(hexagon, samples=2, scheduler=addr)
    assert "no Dask scheduler answered there" in str(e.value) and "\n" not in str(e.value)


def test_a_profile_without_a_tolerance_table_says_so(hexagon, tmp_path):
    from evocad import load_profile

    src = Path(hexagon.profile.source).read_text(encoding="utf-8")
    cut = src[: src.index("[tolerance]")]
    p = tmp_path / "plain.toml"
    p.write_text(cut.replace('name = "connex-hydrogel"', 'name = "plain"'), encoding="utf-8")
    lay = replace(hexagon, profile=load_profile(p))
    with pytest.raises(ProfileError, match=r"has no \[tolerance\] table"):
        tolerance(lay, samples=1, workers=1)
    full = exact_spreads(spec_for(hexagon.profile)).to_dict()
    assert tolerance(lay, samples=1, workers=1, spreads=full).samples[0].error == \
        tolerance(hexagon, samples=1, workers=1, spreads=full).nominal
    bad = tmp_path / "bad.toml"
    bad.write_text(src.replace("truncate_sd = 2.0", "truncate_sd = -1"), encoding="utf-8")
    with pytest.raises(ProfileError, match=r"bad.toml: tolerance.truncate_sd: must satisfy 0 < truncate_sd"):
        spec_for(load_profile(bad))


def test_the_profile_reads_its_tolerance_table_strictly(profile, tmp_path):
    from evocad import load_profile

    assert profile.tolerance == spec_for(profile)
    assert profile.tolerance.modulus_relative_sd == 0.10 and profile.tolerance.truncate_sd == 2.0
    src = Path(profile.source).read_text(encoding="utf-8")
    typo = tmp_path / "typo.toml"
    typo.write_text(src.replace("swelling_relative_sd = 0.05", "swelling_relativ_sd = 0.05"), encoding="utf-8")
    with pytest.raises(ProfileError, match=r"tolerance.swelling_relativ_sd: unknown key \(did you mean 'swelling_relative_sd'"):
        load_profile(typo)
    extra = tmp_path / "extra.toml"
    extra.write_text(src.replace("truncate_sd = 2.0", "truncate_sd = 2.0\nseed = 3"), encoding="utf-8")
    with pytest.raises(ProfileError, match=r"tolerance.seed: unknown key"):
        load_profile(extra)


def test_the_spec_validates_itself():
    with pytest.raises(ProfileError, match="one probability per voxel offset"):
        ToleranceSpec((-1, 0, 1), (0.5, 0.5), (0.25, 0.5, 0.25), 0.1, 0.05, 2.0)
    with pytest.raises(ProfileError, match="distinct integers within -3..3"):
        ToleranceSpec((0, 5), (0.5, 0.5), (0.5, 0.5), 0.1, 0.05, 2.0)


# --------------------------------------------------------------------------------------------------
# dominating elements
# --------------------------------------------------------------------------------------------------


def test_screening_finds_a_planted_effect_and_flags_noise():
    from evocad.app.tolerance.analysis import noise_floor, screen
    from evocad.app.tolerance.perturb import Element

    rng = np.random.default_rng(0)
    n, m = 60, 40
    draws = [Perturbation(i, tuple(int(v) for v in rng.integers(-1, 2, m)), ()) for i in range(n)]
    elems = [Element(f"j{k}", "fold_gap", "voxel") for k in range(m)] + \
        [Element(x, "material", "relative") for x in ("rigid_modulus", "expanding_modulus", "swelling")]
    x7 = np.array([d.gap_offsets[7] for d in draws], float)
    rms = 1.0 + 0.3 * x7 + 0.02 * rng.standard_normal(n)
    top = screen(rms, draws, elems, 5)
    assert top[0]["element"] == "j7" and top[0]["above_noise_floor"]
    assert top[0]["effect_mm_per_unit"] == pytest.approx(0.3, abs=0.02)
    assert not any(t["above_noise_floor"] for t in top[1:])
    assert noise_floor(60, 40) > 2 / math.sqrt(60) and noise_floor(3, 10) == 1.0
    assert noise_floor(1000, 40) < noise_floor(60, 40)
    assert screen(np.ones(n), draws, elems, 5) == []  # no spread: nothing dominates


def test_dominating_elements_carry_a_measured_one_at_a_time_effect(dome, dome_run_1):
    top = dome_run_1.dominating
    assert len(top) == 10 and dome_run_1.settings["checks"] == 10
    contrib = [t["contribution_mm"] for t in top]
    assert contrib == sorted(contrib, reverse=True)
    t = next(t for t in top if t["unit"] == "voxel")
    ids = [e.id for e in elements(dome)]
    k = ids.index(t["element"])
    ng = sum(1 for e in elements(dome) if e.kind == "fold_gap")
    nl = sum(1 for e in elements(dome) if e.kind == "linear_layer")
    vec = [0] * (ng + nl)
    vec[k] = 1
    one = perturbed_layout(dome, Perturbation(0, tuple(vec[:ng]), tuple(vec[ng:])))
    tr = simulate(one, times=activation_times(dome.profile, 4))
    effect = shape_error(tr.positions[-1], dome.target_points)["rms_mm"] - dome_run_1.nominal["rms_mm"]
    assert t["one_at_a_time_mm_per_unit"] == pytest.approx(effect, abs=1e-9)
    assert t["contribution_mm"] == pytest.approx(abs(effect) * t["perturbation_sd"])


# --------------------------------------------------------------------------------------------------
# the command line
# --------------------------------------------------------------------------------------------------


def test_cli_writes_the_json_and_the_png(tmp_path, capsys):
    from evocad.app.cli import main

    out = tmp_path / "tol"
    rc = main(["tolerance", str(ROOT / "models" / "hexagon.toml"), "-o", str(out), "--samples", "3", "--workers", "1",
               "--seed", "4", "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert sorted(p.name for p in out.iterdir()) == ["hexagon.tolerance.json", "hexagon.tolerance.png"]
    doc = json.loads((out / "hexagon.tolerance.json").read_text())
    assert doc["settings"]["samples"] == 3 and doc["settings"]["seed"] == 4 and doc["settings"]["workers"] == 1
    assert "hexagon: 3 samples (seed 4" in text and "p95" in text and "nominal" in text


def test_cli_progress_counts_samples(tmp_path, monkeypatch, capsys):
    """The progress display gets an update for every finished simulation (samples, then checks)."""
    from evocad.app import progress as progress_mod
    from evocad.app.cli import main

    seen: list = []
    orig = progress_mod.Progress.update

    def update(self, done, total):
        seen.append((done, total))
        return orig(self, done, total)

    monkeypatch.setattr(progress_mod.Progress, "update", update)
    rc = main(["tolerance", str(ROOT / "models" / "hexagon.toml"), "-o", str(tmp_path / "o"), "--samples", "3",
               "--workers", "1"])
    assert rc == 0
    total = seen[-1][1]
    assert total >= 3 and seen == [(k, total) for k in range(1, total + 1)]  # samples, then the checks
    assert "simulating 3 samples" in capsys.readouterr().err


@pytest.mark.parametrize("args, words", [
    (["--samples", "0"], "argument --samples: 0 is too small; valid: an integer >= 1"),
    (["--samples", "many"], "argument --samples: 'many' is not an integer"),
    (["--workers", "0"], "argument --workers: 0 is too small"),
    (["--seed", "-3"], "argument --seed: -3 is too small; valid: an integer >= 0"),
    (["--scheduler", "http://localhost:8786"], "argument --scheduler: 'http://localhost:8786' uses an unknown protocol"),
    (["--scheduler", "tcp://localhost"], "is not HOST:PORT"),
])
def test_cli_bad_arguments_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, args, words):
    from evocad.app.cli import main

    out = tmp_path / "never"
    with pytest.raises(SystemExit) as e:
        main(["tolerance", str(ROOT / "models" / "hexagon.toml"), "-o", str(out), *args])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_cli_unreachable_scheduler_and_missing_design_exit_2(tmp_path, capsys, monkeypatch):
    import evocad.app.tolerance.run as run
    from evocad.app.cli import main

    monkeypatch.setattr(run, "CONNECT_TIMEOUT_S", 2.0)
    out = tmp_path / "never"
    rc = main(["tolerance", str(ROOT / "models" / "hexagon.toml"), "-o", str(out), "--quiet",
               "--scheduler", f"tcp://127.0.0.1:{_free_port()}"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "no Dask scheduler answered" in err and len(err.splitlines()) == 1
    rc = main(["tolerance", str(tmp_path / "missing.toml"), "-o", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("evocad: error:") and len(err.splitlines()) == 1
    assert not out.exists()


# runs last: a cluster leaves threads behind, after which the process pool spawns instead of forking
@pytest.mark.slow
def test_a_real_local_dask_cluster_gives_the_process_pool_numbers(dome, dome_run_1):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        seen = []
        res = tolerance(dome, samples=6, seed=11, scheduler=cluster.scheduler_address,
                        progress=lambda done, total: seen.append((done, total)))
        with distributed.Client(cluster.scheduler_address) as c:
            assert len(c.scheduler_info()["workers"]) == 2
    assert _numbers(res) == _numbers(dome_run_1)
    assert res.settings["scheduler"] == cluster.scheduler_address and res.settings["workers"] is None
    assert seen == [(k, 16) for k in range(1, 17)]  # 6 samples, then 10 one-at-a-time checks
    assert res.dominating == dome_run_1.dominating
