"""The Monte-Carlo run: draw every sample, simulate them in parallel, summarize.

Each sample is the layout with one :class:`~evocad.app.tolerance.perturb.Perturbation` applied, simulated to
full activation (a few requested times, the last one where the profile's kinetics reach 1.0; see
:func:`activation_times`) with :func:`evocad.simulate`, and measured against the layout's target with
:func:`evocad.metrics.shape_error` (after rigid registration).  The nominal error is the same computation
with nothing perturbed.

Parallelism: a local process pool (:class:`concurrent.futures.ProcessPoolExecutor`, ``workers`` processes;
``workers=1`` runs in this process) or, with ``scheduler=ADDRESS``, a Dask distributed cluster
(``distributed.Client(ADDRESS)``).  Workers receive the layout as its JSON text and the profile as its
TOML text, never OCP objects; each worker parses them once.  Sample ``i`` draws from its own seed
(``SeedSequence(seed, spawn_key=(i,))``) and its result is stored at index ``i``, so the numbers depend
on the seed only, not on the workers or the scheduler.
"""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from evocad.errors import ParameterError, ProfileError
from evocad.metrics import bbox_diagonal, shape_error

from .address import check_scheduler_address
from .analysis import attach_checks, check_perturbations, screen, varying_elements
from .perturb import Element, Perturbation, draw, elements, perturbed_layout
from .spec import ToleranceSpec, spec_for

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["tolerance", "ToleranceResult", "SampleResult", "Job", "run_sample", "full_activation_time", "activation_times"]

TOP_ELEMENTS = 10
CONNECT_TIMEOUT_S = 10.0


# --------------------------------------------------------------------------------------------------
# what a worker gets and does
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    """Everything a worker needs, as text: the layout JSON and the profile TOML (with its source path)."""

    layout_json: str
    profile_toml: str | None
    profile_name: str
    profile_source: str | None
    activation_steps: int = 4

    @property
    def key(self) -> str:
        h = hashlib.sha1(self.layout_json.encode())
        h.update((self.profile_toml or self.profile_name).encode())
        h.update(str(self.activation_steps).encode())
        return h.hexdigest()


@dataclass
class SampleResult:
    """One simulated sample: its error against the target and its registered final node positions."""

    index: int
    error: dict[str, Any]
    positions: np.ndarray  # (points, 3) mm, registered onto the target
    converged: bool
    seconds: float
    fused: int = 0  # fold joints whose gap was printed at zero voxels


_PREPARED: dict[str, tuple[Any, list[float], dict]] = {}
_JOB: Job | None = None


def _prepare(job: Job) -> tuple[Any, list[float], dict]:
    """(layout, simulated times, calibration cache) of ``job``, parsed once per process."""
    hit = _PREPARED.get(job.key)
    if hit is None:
        from evocad.layout import Layout
        from evocad.profile import Profile, load_profile

        if job.profile_toml is not None:
            prof = Profile.from_dict(tomllib.loads(job.profile_toml), source=job.profile_source)
        else:
            prof = load_profile(job.profile_name)
        layout = Layout.from_json(job.layout_json, profile=prof)
        hit = (layout, activation_times(prof, job.activation_steps), {})
        _PREPARED.clear()
        _PREPARED[job.key] = hit
    return hit


def full_activation_time(profile: Any) -> float:
    """The first time (min) at which the profile's kinetics give an activation fraction of exactly 1.0."""
    t = max(float(profile.kinetics.time_at(0.999)), 1e-3)
    for _ in range(200):
        if float(profile.kinetics.fraction(t)) >= 1.0:
            return t
        t *= 1.25
    raise ProfileError(f"the kinetics of profile {profile.name!r} never reach full activation", source=profile.source)


def activation_times(profile: Any, steps: int) -> list[float]:
    """Times (min) at activation fractions ``1/steps, 2/steps, ..., 1``: the quasi-static path a sample is
    simulated along.  Jumping straight to full activation lets a perturbed grid settle in another,
    higher-energy equilibrium (measured on the sine grid: 2 of 16 samples at 5-10x the RMS error); a few
    states on the way reach the equilibrium of the full 25-frame simulation."""
    fr = [k / steps for k in range(1, steps)]
    return [float(profile.kinetics.time_at(f)) for f in fr] + [full_activation_time(profile)]


def run_sample(job: Job, p: Perturbation) -> SampleResult:
    """Simulate one sample (a pure function of its arguments: what every worker runs)."""
    from evocad import simulate

    layout, times, cache = _prepare(job)
    t0 = time.perf_counter()
    sample = perturbed_layout(layout, p, cache)
    traj = simulate(sample, times=times)
    final = np.asarray(traj.positions[-1], float)
    err = shape_error(final, layout.target_points, register=True)
    reg = np.asarray(traj.registration, float)
    registered = final @ reg[:3, :3].T + reg[:3, 3]
    fused = sum(1 for j in sample.joints if j.kind == "fold" and j.primitive is not None
                and j.primitive.get("tolerance_state") == "fused")
    return SampleResult(p.index, err, registered, bool(traj.metrics.get("converged", True)),
                        time.perf_counter() - t0, fused)


def _init_pool(job: Job) -> None:
    global _JOB
    _JOB = job
    _prepare(job)


def _pool_sample(p: Perturbation) -> SampleResult:
    assert _JOB is not None
    return run_sample(_JOB, p)


# --------------------------------------------------------------------------------------------------
# running the samples
# --------------------------------------------------------------------------------------------------


def _check_int(name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ParameterError(name, value, f"must be an integer >= {lo}")
    return int(value)


def _pool_context() -> Any:
    """fork where it is safe (no other threads: the workers inherit the imported modules), else spawn."""
    if "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


def _run_pool(job: Job, draws: Sequence[Perturbation], workers: int, tick: Callable[[], None]) -> list[SampleResult]:
    if workers == 1:
        out = []
        for p in draws:
            out.append(run_sample(job, p))
            tick()
        return out
    results: list[SampleResult | None] = [None] * len(draws)
    with ProcessPoolExecutor(max_workers=min(workers, len(draws)), mp_context=_pool_context(),
                             initializer=_init_pool, initargs=(job,)) as ex:
        futs = {ex.submit(_pool_sample, p): k for k, p in enumerate(draws)}
        try:
            for f in as_completed(futs):
                results[futs[f]] = f.result()
                tick()
        except BaseException:
            for f in futs:
                f.cancel()
            raise
    return results  # type: ignore[return-value]


def _connect(address: str) -> Any:
    """A ``distributed.Client`` for the scheduler at ``address`` (one-line error if none answers)."""
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - the cluster extra
        raise ParameterError("scheduler", address, "needs the 'cluster' extra: pip install 'evocad[cluster]'") from None
    try:
        return Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
    except (OSError, ValueError, TypeError) as exc:
        raise ParameterError("scheduler", address, f"no Dask scheduler answered there within {CONNECT_TIMEOUT_S:g} s "
                             f"({type(exc).__name__}: {' '.join(str(exc).split())[:160]})",
                             "start one with `dask scheduler` and `dask worker ADDRESS`") from None


def _run_dask(job: Job, draws: Sequence[Perturbation], client: Any, tick: Callable[[], None]) -> list[SampleResult]:
    from distributed import as_completed as dask_completed

    job_f = client.scatter(job, broadcast=True, hash=False)
    futs = [client.submit(run_sample, job_f, p, pure=False) for p in draws]
    index = {f.key: k for k, f in enumerate(futs)}
    results: list[SampleResult | None] = [None] * len(draws)
    try:
        for f in dask_completed(futs):
            results[index[f.key]] = f.result()
            tick()
    except BaseException:
        client.cancel(futs)
        raise
    return results  # type: ignore[return-value]


# --------------------------------------------------------------------------------------------------
# the result
# --------------------------------------------------------------------------------------------------


@dataclass
class ToleranceResult:
    """A tolerance run: nominal error, per-sample errors, their percentiles and the dominating elements.

    Errors are RMS / max distances (mm, and % of the target's bounding-box diagonal) of the registered
    final shape to the target points.  ``positions`` holds every sample's registered final points
    (samples, points, 3) and ``nominal_positions`` the nominal ones (for the error-band picture).
    """

    name: str
    settings: dict[str, Any]
    nominal: dict[str, Any]
    samples: list[SampleResult]
    draws: list[Perturbation]
    elements: list[Element]
    target: np.ndarray
    nominal_positions: np.ndarray
    seconds: float = 0.0
    dominating: list[dict[str, Any]] = field(default_factory=list)

    @property
    def rms(self) -> np.ndarray:
        return np.array([s.error["rms_mm"] for s in self.samples])

    @property
    def positions(self) -> np.ndarray:
        return np.array([s.positions for s in self.samples])

    def percentiles(self) -> dict[str, dict[str, float]]:
        """p50 / p95 / max over the samples of the RMS and max error (mm and % diag)."""
        out = {}
        for key in ("rms_mm", "rms_pct_diag", "max_mm", "max_pct_diag"):
            v = np.array([s.error[key] for s in self.samples])
            out[key] = {"p50": float(np.percentile(v, 50)), "p95": float(np.percentile(v, 95)), "max": float(v.max())}
        return out

    def node_errors(self) -> np.ndarray:
        """(samples, points) distance (mm) of every registered sample point to its target point."""
        return np.linalg.norm(self.positions - self.target[None], axis=-1)

    def node_percentiles(self) -> dict[str, np.ndarray]:
        e = self.node_errors()
        return {"p5": np.percentile(e, 5, axis=0), "p50": np.percentile(e, 50, axis=0),
                "p95": np.percentile(e, 95, axis=0), "max": e.max(axis=0),
                "nominal": np.linalg.norm(self.nominal_positions - self.target, axis=1)}


# --------------------------------------------------------------------------------------------------
# the entry point
# --------------------------------------------------------------------------------------------------


def _job_for(layout: Any, steps: int) -> Job:
    prof = layout.profile
    text = None
    src = getattr(prof, "source", None)
    if src and Path(src).is_file():
        text = Path(src).read_text(encoding="utf-8")
    return Job(layout.to_json(indent=None), text, prof.name, src, steps)


def _check_scheduler(scheduler: Any) -> str | None:
    if scheduler is None:
        return None
    try:
        return check_scheduler_address(scheduler)
    except ValueError as exc:
        raise ParameterError("scheduler", scheduler, "must be a Dask scheduler address [PROTOCOL://]HOST:PORT "
                             "(tcp, tls, ws, wss, ucx; or inproc://), e.g. tcp://10.0.0.5:8786") from None


def tolerance(layout: Any, samples: int = 64, seed: int = 0, workers: int | None = None, scheduler: str | None = None,
              spreads: "ToleranceSpec | Mapping[str, Any] | None" = None,
              progress: Callable[[int, int], None] | None = None, activation_steps: int = 4,
              checks: int = TOP_ELEMENTS) -> ToleranceResult:
    """Monte-Carlo tolerance analysis of ``layout`` under print and material variation.

    ``samples`` perturbed copies (see :mod:`evocad.app.tolerance.perturb`; distributions from the profile's
    ``[tolerance]`` table, overridden by ``spreads``) are simulated at full activation on ``workers`` local
    processes (default ``os.cpu_count()``; 1: in this process) or on the Dask cluster at ``scheduler``.
    ``progress(done, total)`` counts simulations done: the samples, then the one-at-a-time ``checks`` of
    the dominating elements (see :mod:`evocad.app.tolerance.analysis`; 0: none).  Each sample is simulated
    through ``activation_steps`` equal activation steps to full activation (see :func:`activation_times`).
    Deterministic for a given ``seed``.
    """
    n = _check_int("samples", samples, 1)
    s = _check_int("seed", seed, 0)
    w = _check_int("workers", (os.cpu_count() or 1) if workers is None else workers, 1)
    address = _check_scheduler(scheduler)
    steps = _check_int("activation_steps", activation_steps, 1)
    n_checks = _check_int("checks", checks, 0)
    spec = spec_for(layout.profile, spreads)
    if len(layout.target_points) == 0:
        raise ParameterError("layout", layout.name, "has no target points to measure the error against")
    t0 = time.perf_counter()
    client = _connect(address) if address is not None else None
    try:
        return _tolerance(layout, n, s, w, address, client, spec, steps, n_checks, progress, t0)
    finally:
        if client is not None:
            client.close()


def _tolerance(layout: Any, n: int, s: int, w: int, address: str | None, client: Any, spec: ToleranceSpec, steps: int,
               n_checks: int,
               progress: Callable[[int, int], None] | None, t0: float) -> ToleranceResult:
    job = _job_for(layout, steps)
    elems = elements(layout)
    n_gaps = sum(1 for e in elems if e.kind == "fold_gap")
    n_layers = sum(1 for e in elems if e.kind in ("linear_layer", "ring_layer"))
    draws = [draw(spec, n_gaps, n_layers, s, i) for i in range(n)]
    nominal = run_sample(job, Perturbation(-1, (0,) * n_gaps, (0,) * n_layers))
    planned = min(n_checks, int(varying_elements(draws).sum())) if n >= 3 else 0
    total = n + planned
    done = [0]
    lock = threading.Lock()

    def tick() -> None:
        with lock:
            done[0] += 1
            if progress is not None:
                progress(done[0], total)

    def run(batch: Sequence[Perturbation]) -> list[SampleResult]:
        if not batch:
            return []
        return _run_dask(job, batch, client, tick) if client is not None else _run_pool(job, batch, w, tick)

    results = run(draws)
    top = screen(np.array([r.error["rms_mm"] for r in results]), draws, elems, planned)
    checks = check_perturbations(top, n_gaps, n_layers, spec)
    top = attach_checks(top, checks, run(checks), float(nominal.error["rms_mm"]))
    if progress is not None and done[0] < total:
        progress(total, total)
    target = np.asarray(layout.target_points, float)
    settings = {
        "samples": n, "seed": s, "workers": None if client is not None else w,
        "scheduler": address, "checks": len(checks),
        "spreads": spec.to_dict(), "voxel_mm": layout.profile.printer.xy_resolution,
        "activation": f"full (fraction 1.0), reached in {steps} equal steps", "activation_steps": steps,
        "profile": layout.profile.name,
        "diag_mm": bbox_diagonal(target), "seed_rule": "sample i draws from numpy SeedSequence(seed, spawn_key=(i,))",
    }
    res = ToleranceResult(layout.name, settings, nominal.error, results, draws, elems, target, nominal.positions,
                          time.perf_counter() - t0)
    res.dominating = top
    return res
