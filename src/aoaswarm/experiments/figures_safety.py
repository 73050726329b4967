"""Safety and generality sections of the report (DESIGN sections 12-13, issue 14 item 4).

``safety``: every planner (straight line, CRTO, DCAG) in calm air with M = 2, 3, 5 UAVs and
in the paper's wind with M = 3; per row the safety metrics of the true paths
(:attr:`aoaswarm.sim.SimulationResult.safety`, DESIGN section 10: minimum pair distance,
minimum and maximum true range, violating runs and run-steps). Where the simulator does
not provide them yet, the same quantities at the decision steps only (no segment checks),
from the true positions, and the report says so.

``generality``: the DCAG model that flew each swarm size and its envelope: the model's
spec against the scenario's planning context (:meth:`PolicySpec.envelope_mismatch`), its
training and held-out deviation from the model metadata.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures_base import Record, claim
from .figures_common import figure, fmt, save_png, write_csv
from .verdicts import AtMost, Measurement

#: the paper's three start positions and two more behind them for M = 5 (ours)
FIVE_START = (
    (-9600.0, -5000.0),
    (-10000.0, -5000.0),
    (-10000.0, -5400.0),
    (-9600.0, -5400.0),
    (-9800.0, -5200.0),
)

#: scenario label -> (preset, updates)
SCENARIOS = {
    "calm, M = 2": ("paper-2uav", {}),
    "calm, M = 3": ("paper-3uav", {}),
    "calm, M = 5": ("paper-3uav", {"swarm.start": [list(p) for p in FIVE_START]}),
    "wind, M = 3": ("paper-3uav-wind", {}),
}
PLANNERS = ("straight", "crto", "dcag")


def safety_summary(result) -> tuple[dict, str]:
    """DESIGN-10 safety summary of a result and where it came from.

    ``result.safety.summary()`` when the simulator provides it (``"sim.safety"``), else the
    same keys from the true positions at the decision steps (``"steps only"``).
    """
    s = getattr(result, "safety", None)
    if s is not None and hasattr(s, "summary"):
        return dict(s.summary()), "sim.safety (true paths and segments)"
    sc = result.scenario
    c = sc.constraints
    pos = np.asarray(result.positions)
    em = np.asarray(result.emitter)[:, :, None, :]
    r = np.hypot(*(pos - em).transpose(3, 0, 1, 2))  # (B, K+1, M)
    i, j = np.triu_indices(pos.shape[2], k=1)
    d = pos[:, :, i] - pos[:, :, j]
    dist = np.hypot(d[..., 0], d[..., 1])  # (B, K+1, P)
    c_high = c.c_high if c.c_high is not None else np.inf
    tol = 1.0
    kinds = {
        "collision": (dist < c.c_low - tol).any(-1),
        "range_low": (r < c.r_low - tol).any(-1),
        "range_high": (r > c.r_high + tol).any(-1),
        "comms": (dist > c_high + tol).any(-1),
    }
    bad = np.zeros(r.shape[:2], dtype=bool)
    for v in kinds.values():
        bad |= v
    return {
        "min_pair_distance_m": float(dist.min()),
        "min_range_m": float(r.min()),
        "max_range_m": float(r.max()),
        "violating_runs": int(bad.any(axis=1).sum()),
        "violating_run_steps": float(bad.mean()),
        "counts": {k: int(v.sum()) for k, v in kinds.items()},
    }, "steps only (aoaswarm.sim.safety not available)"


def _dcag_options(run, m: int):
    """Options and notes of the DCAG model flown at ``m`` UAVs.

    The per-M network where one is bundled (as the closed-loop figures fly it); otherwise
    ``model=auto``, which picks the bundled size-independent policy when the run's envelope
    is its own (or trains one for the envelope), and the note names the file that flew.
    """
    from ..learning import bundled_model_path
    from ..planners.dcag import DCAGPlanner
    from .figures_learning import dcag_model

    if bundled_model_path(m) is not None:
        opts, _, notes = dcag_model(run, m)
        return opts, notes
    pl = DCAGPlanner("auto", progress=run.progress)
    pl.reset(batch=1, n_uavs=m, context=run.scenario("paper-3uav").planning_context())
    path = Path(pl.policy.source)
    return {"model": str(path)}, [
        f"DCAG M = {m}: no per-M network; flying {path.name} (model=auto, {pl.origin})."
    ]


def safety(run) -> list[Record]:
    rows, notes, sources = [], [], set()
    for label, (name, upd) in SCENARIOS.items():
        sc = run.scenario(name).with_updates(upd) if upd else run.scenario(name)
        m = len(sc.swarm.start)
        full = sc
        for planner in PLANNERS:
            sc = full
            opts = None
            if planner == "dcag":
                opts, n = _dcag_options(run, m)
                if opts is None:
                    notes.extend(n)
                    continue
            if not run.has_simulation(sc, planner, opts):
                # not flown by a figure of this run: a quarter of the runs (time budget)
                sc = sc.with_updates(runs=max(4, sc.runs // 4))
            res = run.simulate(sc, planner, opts, label=f"{planner} {label}")
            summ, src = safety_summary(res)
            sources.add(src)
            rows.append({"scenario": label, "planner": planner, "runs": res.runs, **summ})
    keys = ("min_pair_distance_m", "min_range_m", "max_range_m", "violating_runs")
    cols = {
        "scenario": [r["scenario"] for r in rows],
        "planner": [r["planner"] for r in rows],
        "runs": [r["runs"] for r in rows],
        **{k: [r[k] for r in rows] for k in keys},
        "violating_run_steps": [r["violating_run_steps"] for r in rows],
        **{
            f"count_{k}": [r["counts"].get(k, 0) for r in rows]
            for k in ("collision", "range_low", "range_high", "comms")
        },
    }
    data = write_csv(run, "safety.csv", cols, header=[f"source: {', '.join(sorted(sources))}"])
    fig, axes = figure(1, 2, size=(11.0, 4.2))
    labels = [f"{r['planner']}\n{r['scenario']}" for r in rows]
    x = np.arange(len(rows))
    axes[0].bar(x, [100 * r["violating_run_steps"] for r in rows], color="tab:red")
    axes[0].set_ylabel("violating run-steps [%]")
    axes[1].bar(x, [r["min_pair_distance_m"] for r in rows], color="tab:blue")
    c_low = run.scenario("paper-3uav").constraints.c_low
    axes[1].axhline(c_low, color="k", ls=":", lw=1, label=f"c_l = {fmt(c_low)} m")
    axes[1].set_ylabel("minimum pair distance [m]")
    axes[1].legend(fontsize="small")
    for ax in axes:
        ax.set_xticks(x, labels, rotation=90, fontsize=6)
    axes[0].set_title("constraint violations on the true paths")
    axes[1].set_title("closest approach of two UAVs")
    img = save_png(run, fig, "safety.png")
    claims = []
    for r in rows:
        claims.append(
            claim(
                f"{r['planner']}, {r['scenario']}: constraints hold on the true paths",
                "the headings satisfy eqs. 39-43 (turn, range, collision, comms)",
                f"violating run-steps {fmt(100 * r['violating_run_steps'])} % "
                f"({r['violating_runs']} of {r['runs']} runs); closest pair "
                f"{fmt(r['min_pair_distance_m'])} m, true range "
                f"{fmt(r['min_range_m'])} .. {fmt(r['max_range_m'])} m",
                AtMost(0.0, partly=0.01, quantity="share of violating run-steps"),
                {k: r[k] for k in (*keys, "violating_run_steps")},
                judged=r["violating_run_steps"],
            )
        )
    notes.append(
        "Rows flown by a figure of this run reuse its simulations; the others fly a quarter "
        "of the Monte Carlo runs (column runs)."
    )
    notes.append(
        "Metrics source: " + ", ".join(sorted(sources)) + ". Violation: a true range below R_l "
        "or above R_h, or a pair closer than c_l or farther than c_h, by more than 1 m "
        "(DESIGN section 12)."
    )
    return [
        Record(
            key="safety",
            title="Safety: constraints on the true paths, per planner and scenario",
            caption="Each planner flies the paper's scenarios (calm air with 2, 3 and 5 UAVs, "
            "the paper's wind with 3); the constraints are checked on the true paths.",
            image=img,
            data=data,
            claims=claims,
            notes=notes,
            group="safety",
            params={
                "scenarios": {k: v[0] for k, v in SCENARIOS.items()},
                "runs": run.settings.runs,
            },
        )
    ]


# -- generality -------------------------------------------------------------------------------
def model_envelope(path, n_uavs: int, context) -> dict:
    """What a DCAG model file says about itself and whether ``context`` is inside it."""
    from ..learning.export import load_weights
    from ..planners.dcag.setpolicy import SET_KIND

    try:
        _, spec, meta = load_weights(path)
    except ValueError as exc:
        if SET_KIND not in str(exc):
            raise
        return _set_model_envelope(path, n_uavs, context)
    mismatch = list(spec.envelope_mismatch(n_uavs, context))
    tr = meta.get("training") or {}
    return {
        "model": str(getattr(path, "name", path)),
        "mode": spec.mode,
        "head": spec.head,
        "hidden": list(spec.hidden),
        "trained_uavs": spec.n_uavs,
        "envelope": meta.get("envelope")
        or {
            "u_max_rad": spec.u_max,
            "n_headings": spec.n_headings,
            "r_low_m": spec.r_low,
            "r_high_m": spec.r_high,
            "c_low_m": spec.c_low,
            "step_m": spec.step,
        },
        "envelope_source": "metadata 'envelope'" if meta.get("envelope") else "PolicySpec fields",
        "mismatch": mismatch,
        "optimizer": tr.get("optimizer"),
        "generation": tr.get("generation"),
        "test_deg": tr.get("test_deg"),
    }


def _set_model_envelope(path, n_uavs: int, context) -> dict:
    """:func:`model_envelope` of a size-independent (deep-sets) model: its recorded envelope
    against the one of ``context``'s labels, and its held-out deviation at ``n_uavs``."""
    from ..planners.dcag.envelope import Envelope
    from ..planners.dcag.setpolicy import SetPolicy

    pol = SetPolicy.load(path)
    meta = pol.metadata
    held = (meta.get("held_out_deg") or {}).get(str(n_uavs))
    sizes = meta.get("train_sizes") or []
    return {
        "model": str(getattr(path, "name", path)),
        "mode": "size-independent",
        "head": "classes",
        "hidden": [*pol.spec.encoder, *pol.spec.head],
        "trained_uavs": f"{min(sizes)}..{max(sizes)}" if sizes else "",
        "envelope": meta.get("envelope"),
        "envelope_source": "metadata 'envelope'",
        "mismatch": list(pol.mismatch(Envelope.from_context(n_uavs, context))),
        "optimizer": "adam",
        "generation": (meta.get("training") or {}).get("epochs"),
        "test_deg": [held] if held is not None else None,
    }


def generality(run) -> list[Record]:
    rows, notes = [], []
    for label, (name, upd) in SCENARIOS.items():
        if label.startswith("wind"):
            continue
        sc = run.scenario(name).with_updates(upd) if upd else run.scenario(name)
        m = len(sc.swarm.start)
        opts, n = _dcag_options(run, m)
        if opts is None:
            notes.extend(n)
            rows.append({"scenario": label, "model": "none", "mismatch": ["no model"]})
            continue
        from ..learning import bundled_model_path

        path = Path(opts["model"]) if opts.get("model") else bundled_model_path(m)
        env = model_envelope(path, m, sc.planning_context())
        rows.append({"scenario": label, **env})
    cols = {
        "scenario": [r["scenario"] for r in rows],
        "model": [r["model"] for r in rows],
        "mode": [r.get("mode", "") for r in rows],
        "trained_uavs": [r.get("trained_uavs", "") for r in rows],
        "hidden": [str(r.get("hidden", "")) for r in rows],
        "envelope": [str(r.get("envelope", "")) for r in rows],
        "mismatch": ["; ".join(r["mismatch"]) or "inside" for r in rows],
        "test_deg": [str(r.get("test_deg", "")) for r in rows],
    }
    data = write_csv(run, "generality.csv", cols)
    claims = []
    for r in rows:
        inside = not r["mismatch"]
        if r["model"] == "none":
            claims.append(
                claim(
                    f"DCAG model for {r['scenario']}",
                    "one network per UAV, trained for the swarm it flies (sec. V)",
                    "no DCAG model for this swarm size on this version: not flown",
                    Measurement("which model flew"),
                    r,
                )
            )
            continue
        claims.append(
            claim(
                f"DCAG model for {r['scenario']}",
                "one network per UAV, trained for the swarm it flies (sec. V)",
                f"{r['model']} ({r.get('mode', '-')} mode, trained for M = "
                f"{r.get('trained_uavs', '-')}, hidden {r.get('hidden', '-')}, held-out "
                f"{', '.join(fmt(v) for v in (r.get('test_deg') or [])) or 'n/a'} deg); "
                + (
                    "scenario inside its envelope"
                    if inside
                    else "outside: " + "; ".join(r["mismatch"])
                ),
                Measurement("which model flew, and whether the scenario is inside its envelope"),
                r,
            )
        )
    notes.append(
        "Envelope (DESIGN section 13): the quantities the CRTO labels depend on. "
        "Source of each row's envelope: "
        + ", ".join(sorted({r["envelope_source"] for r in rows if "envelope_source" in r}))
        + "."
    )
    return [
        Record(
            key="generality",
            title="Generality: the DCAG models that flew and their envelopes",
            caption="Per swarm size, the model the closed-loop figures fly, its architecture, "
            "training and envelope, and whether the scenario lies inside it.",
            image=None,
            data=data,
            claims=claims,
            notes=notes,
            group="generality",
        )
    ]
