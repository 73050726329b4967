"""DCAG figures: Table 1 (training rows), Fig. 10 (deviation per generation), Fig. 11 (closed
loop with the networks of 0/100/1000/10000 generations), and the trained networks the other
closed-loop figures fly.

Datasets come from :func:`aoaswarm.learning.generate_chunk` (in chunks through
:func:`aoaswarm.parallel.run_chunks`), training from :func:`aoaswarm.learning.train.train`,
the closed loop from :class:`aoaswarm.planners.dcag.DCAGPlanner` in the simulator.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ..errors import InputError
from .figures_base import Record, claim
from .figures_common import (
    figure,
    fmt,
    median_error,
    median_run,
    paths_csv,
    save_png,
    write_csv,
)
from .verdicts import AtMost, Between, Measurement, NotComparable

#: the paper's Table 1 (UAV 1 | UAV 2: r, phi[-pi,pi], phi[0,2pi], Phi[-pi,pi], Phi[0,2pi])
PAPER_TABLE1 = (
    (4059, 1.53, 0.96, 0.01, 0.43, 2861, -0.05, 4.99, -2.43, 1.79),
    (11056, -1.13, 3.29, 0.81, 0.34, 2769, 0.16, 5.01, 2.8, 0.51),
    (12416, 2.27, 2.79, 0.02, 2.04, 11281, 0.46, 5.64, -2.34, 1.69),
    (14099, -2.08, 5.16, 0.23, 4.41, 5051, 2.3, 1.82, 2.19, 0.77),
    (10567, 0.32, 3.56, -2.9, 5.54, 2492, -1.84, 3.19, -1.11, 0.58),
    (2912, -2.72, 5.09, -2.73, 5.41, 11609, 1.97, 0.6, 1.68, 3.69),
    (6076, -2.18, 5.68, -0.89, 5.48, 2977, 0.13, 3.71, 1.74, 0.79),
    (2121, 1.88, 3.63, -1.09, 1.18, 5852, -0.06, 4.57, 2.03, 1.75),
    (7488, -0.06, 0.64, 2.23, 6.08, 3737, 1.19, 2.37, -3.14, 5.21),
    (9566, -0.12, 0.94, -1.54, 1.71, 3633, -3.07, 2, -2.42, 0.44),
)
_COLS = ("r", "phi_pi", "phi_2pi", "Phi_pi", "Phi_2pi")


# -- datasets and training --------------------------------------------------------------------
def _context(run, m: int):
    return run.scenario("paper-2uav" if m == 2 else "paper-3uav").planning_context()


def dataset(run, m: int, *, paper: bool = False):
    """The run's CRTO-labelled training set for ``m`` UAVs (cached, saved as Parquet)."""

    def make():
        from ..learning import DatasetConfig, assemble_chunks, generate_chunk
        from ..parallel import run_chunks

        s = run.settings
        ctx = _context(run, m)
        cfg = DatasetConfig(
            n_uavs=m,
            n_samples=s.dataset_samples,
            seed=s.seed + m,
            chunk_size=min(1024, s.dataset_samples),
            spot_check=4,
            **({"turn_limited": False} if paper else {}),
        )
        run.log(
            f"  dataset M = {m} ({'paper-style' if paper else 'turn-limited'} labels): "
            f"{cfg.n_samples} configurations in {cfg.n_chunks} chunks"
        )
        chunks = run_chunks(
            functools.partial(generate_chunk, config=cfg, context=ctx),
            list(range(cfg.n_chunks)),
            workers=s.workers,
            scheduler=s.scheduler,
            progress=run.progress,
            desc=f"dataset M={m}",
            seed=cfg.seed,
        )
        ds = assemble_chunks(chunks, cfg, ctx)
        ds.save(run.path(f"data/dataset_m{m}{'_paper' if paper else ''}.parquet"))
        return ds

    return run.cached(("dataset", m, paper), make)


def torch_available() -> bool:
    from importlib.util import find_spec

    try:
        return find_spec("torch") is not None
    except (ImportError, ValueError):  # a broken or blocked installation
        return False


def training(run, m: int, *, paper: bool = False):
    """Train one of the run's networks for ``m`` UAVs (cached); ``(TrainResult, TrainConfig)``.

    ``paper=True``: the paper's mode (inputs r and phi in both ranges, dual output; for M = 2
    the 4 hidden layers of 12 units of its sec. VI-B), trained by CMA-ES (the paper's
    evolutionary algorithm) on paper-style labels, with checkpoints at
    ``settings.checkpoints``. ``paper=False``: our improved mode (rotation-invariant sin/cos
    features, current headings, a classifier over the candidate turns), trained with
    ``settings.optimizer`` for ``settings.improved_generations``; ``None`` when that needs
    torch and torch is not installed (the ``[train]`` extra).
    """

    def make():
        from ..learning import PolicySpec
        from ..learning.train import TrainConfig, train

        s = run.settings
        ctx = _context(run, m)
        if paper:
            hidden = (12,) * 4 if m == 2 else (2 * m,) * m
            spec = PolicySpec.from_context(m, ctx, mode="paper", hidden=hidden)
            # separable CMA-ES: O(n) per sample, no eigendecompositions of the 578-parameter
            # covariance (the full one costs seconds per generation)
            cfg = TrainConfig(
                optimizer="cmaes",
                generations=s.generations,
                checkpoints=s.checkpoints,
                seed=s.seed,
                cma_diagonal=True,
            )
        else:
            if s.optimizer == "adam" and not torch_available():
                run.log("  torch is not installed: the improved-mode training is skipped")
                return None
            spec = PolicySpec.from_context(m, ctx)
            cfg = TrainConfig(
                optimizer=s.optimizer,
                generations=s.improved_generations,
                checkpoints=(s.improved_generations,),
                seed=s.seed,
            )
        ds = dataset(run, m, paper=paper)
        stem = run.path(f"models/dcag_m{m}{'_paper' if paper else ''}.onnx")
        run.log(
            f"  train M = {m} ({spec.mode} mode, {cfg.optimizer}, {cfg.generations} "
            f"generations, checkpoints {list(cfg.checkpoints)})"
        )
        res = train(ds, spec, cfg, checkpoint_stem=stem, progress=run.progress)
        return res, cfg

    return run.cached(("training", m, paper), make)


def checkpoint(run, m: int, generation: int, *, paper: bool = True) -> str:
    """Path of the checkpoint of ``generation`` of one of the run's trainings."""
    from ..learning.train import checkpoint_path

    got = training(run, m, paper=paper)
    if got is None:
        raise InputError(f"no {'paper' if paper else 'improved'}-mode training for M = {m}")
    p = checkpoint_path(run.path(f"models/dcag_m{m}{'_paper' if paper else ''}.onnx"), generation)
    if str(p) not in got[0].checkpoints and not Path(p).is_file():
        raise InputError(f"no checkpoint of generation {generation} for M = {m}")
    return str(p)


def dcag_model(run, m: int) -> tuple[dict, str, list[str]]:
    """Planner options, label and notes of the DCAG network the closed-loop figures fly.

    ``model=auto`` where a model for ``m`` UAVs is bundled (the bundled model if the run's
    envelope is its own, else one trained for the envelope and cached); otherwise the network
    trained in this run (improved mode if torch is there, else the paper mode). The note
    names the model that flies and its envelope.
    """
    from ..learning import bundled_model_path

    p = bundled_model_path(m)
    if p is not None:  # model=auto: the bundled model if the run's envelope is its own
        from ..planners.dcag import DCAGPlanner

        pl = DCAGPlanner("auto", progress=run.progress)
        pl.reset(batch=1, n_uavs=m, context=run.scenario(f"paper-{m}uav").planning_context())
        path = Path(pl.policy.source)
        what = "the bundled model" if pl.origin == "bundled" else "a model trained for this run's"
        what += "" if pl.origin == "bundled" else f" envelope ({pl.origin}, model=auto)"
        env = pl.policy.envelope
        env_txt = ", ".join(f"{k} {v}" for k, v in env.to_dict().items() if v is not None)
        note = f"DCAG: {what} {path.name} ({_model_meta(path)}); envelope: {env_txt}."
        return {"model": str(path)}, "DCAG", [note]
    paper = training(run, m) is None
    _, cfg = training(run, m, paper=paper)
    path = checkpoint(run, m, cfg.generations, paper=paper)
    note = (
        f"DCAG: no bundled model for M = {m}; flying the network trained in this run "
        f"({cfg.optimizer}, {cfg.generations} generations, {Path(path).name})."
    )
    return {"model": path}, "DCAG", [note]


def _model_meta(path) -> str:
    from ..learning.export import load_weights

    try:
        _, spec, meta = load_weights(path)
    except ValueError:
        return "metadata unreadable"
    tr = meta.get("training") or {}
    test = tr.get("test_deg")
    dev = f", held-out deviation {', '.join(fmt(v) for v in test)} deg" if test else ""
    return (
        f"{spec.mode} mode, {tr.get('optimizer', '?')}, {tr.get('generation', '?')} "
        f"generations{dev}"
    )


def _history_at(history, generation: int, split: str, metric: str = "deg"):
    """Per-UAV ``{split}_{metric}`` at the recorded generation nearest ``generation``."""
    gens = sorted({h["generation"] for h in history})
    g = min(gens, key=lambda x: abs(x - generation))
    rows = sorted((h for h in history if h["generation"] == g), key=lambda h: h["uav"])
    return [h.get(f"{split}_{metric}", float("nan")) for h in rows], g


# -- Table 1 ----------------------------------------------------------------------------------
def table1(run) -> list[Record]:
    """Ten rows of our M = 2 training set in the paper's Table 1 layout."""
    from ..core.angles import wrap_2pi

    ds = dataset(run, 2, paper=True)
    tab = ds.to_table()
    cols = {c: tab[c].to_numpy() for c in tab.column_names}
    n = min(10, ds.n_configs)
    rows = {}
    for a in range(2):
        sel = np.flatnonzero(cols["uav"] == a)[:n]
        for c in _COLS:
            rows[f"uav{a + 1}_{c}"] = cols[c][sel]
    data = write_csv(
        run,
        "table1.csv",
        {"config": np.arange(n), **rows},
        header=[
            "r [m]; phi: bearing UAV -> emitter [rad] in [-pi, pi] and "
            "[0, 2pi]; Phi: CRTO-optimal next heading [rad] (paper-style: "
            "full circle)"
        ],
    )
    fig, ax = figure(size=(11.0, 0.45 * n + 1.2))
    ax.axis("off")
    head = [
        f"{c}{a}"
        for a in (1, 2)
        for c in ("r", "phi[-pi,pi]", "phi[0,2pi]", "Phi[-pi,pi]", "Phi[0,2pi]")
    ]
    cells = [
        [
            f"{rows[f'uav{a}_{c}'][i]:.0f}" if c == "r" else f"{rows[f'uav{a}_{c}'][i]:.2f}"
            for a in (1, 2)
            for c in _COLS
        ]
        for i in range(n)
    ]
    t = ax.table(cellText=cells, colLabels=head, loc="center")
    t.auto_set_font_size(False)
    t.set_fontsize(8)
    ax.set_title("Table 1 (ours): training rows of the 2-UAV data set")
    img = save_png(run, fig, "table1.png")
    ours_err = max(
        float(np.max(np.abs(wrap_2pi(rows[f"uav{a}_phi_pi"]) - rows[f"uav{a}_phi_2pi"])))
        for a in (1, 2)
    )
    paper = np.array(PAPER_TABLE1, dtype=float)
    pe = np.abs(np.asarray(wrap_2pi(paper[:, [1, 6]])) - paper[:, [2, 7]])
    pe = np.minimum(pe, 2 * np.pi - pe)
    consistent = int(np.sum(pe < 0.02))
    r_all = cols["r"]
    c = ds.metadata.get("context", {}).get("constraints", {})
    return [
        Record(
            key="table1",
            title="Table 1: example rows of the 2-UAV training set",
            caption="Example of dual machine cooperative passive location data set.",
            image=img,
            data=data,
            claims=[
                claim(
                    "phi[0,2pi] is phi[-pi,pi] wrapped",
                    "not in the printed rows "
                    f"(erratum 8): {consistent} of {paper.size // 5} angles consistent",
                    f"max |wrap_2pi(phi_pi) - phi_2pi| = {fmt(ours_err)} rad",
                    AtMost(
                        1e-9, quantity="max |wrap_2pi(phi_pi) - phi_2pi| of our rows", unit="rad"
                    ),
                    ours_err,
                ),
                claim(
                    "ranges r within [R_l, R_h]",
                    f"{fmt(c.get('r_low'))} .. "
                    f"{fmt(c.get('r_high'))} m (printed rows: 2121 .. 14099 m)",
                    f"{fmt(r_all.min())} .. {fmt(r_all.max())} m over {ds.n_configs} "
                    "configurations",
                    AtMost(1e-6, quantity="largest excursion outside [R_l, R_h]", unit="m"),
                    [r_all.min(), r_all.max()],
                    judged=max(
                        float(c.get("r_low", 0) - r_all.min()),
                        float(r_all.max() - c.get("r_high", 1e99)),
                        0.0,
                    ),
                ),
            ],
            params={
                "configurations": ds.n_configs,
                "seed": ds.metadata["config"]["seed"],
                "labels": "CRTO (fast solver), full circle",
                **ds.metadata.get("spot_check", {}),
            },
            notes=[
                "Our rows are drawn and labelled by aoaswarm.learning.generate_chunk; the "
                "paper's rows are not reproducible data (erratum 8)."
            ],
        )
    ]


# -- Fig. 10 ----------------------------------------------------------------------------------
def fig10(run) -> list[Record]:
    """Train/test mean deviation per generation for each UAV's network (M = 2)."""
    from ..plots.learning import plot_training

    pres, pcfg = training(run, 2, paper=True)
    imp = training(run, 2)
    fig, axes = figure(2 if imp else 1, 2, size=(10.0, 7.0 if imp else 3.8), squeeze=False)
    plot_training(pres.history, baselines=pres.baselines, axes=axes[0])
    for a, ax in enumerate(axes[0]):
        ax.set_title(f"({'ab'[a]}) UAV {a + 1}: paper mode, CMA-ES")
    runs = [("paper mode", pres, pcfg)]
    if imp:
        plot_training(imp[0].history, baselines=imp[0].baselines, axes=axes[1])
        for a, ax in enumerate(axes[1]):
            ax.set_title(f"UAV {a + 1}: improved mode, {imp[1].optimizer}")
        runs.append(("improved mode", *imp))
    for ax in axes.ravel():
        ax.set_xlim(left=0.0)  # generations are >= 0 (symlog axis)
    img = save_png(run, fig, "fig10.png")
    keys = ("generation", "uav", "train_deg", "test_deg", "train_paper_deg", "test_paper_deg")
    rows = {k: [] for k in ("mode", "optimizer", *keys)}
    for mode, r, c in runs:
        for h in r.history:
            rows["mode"].append(mode)
            rows["optimizer"].append(c.optimizer)
            for k in keys:
                rows[k].append(h.get(k, float("nan")) + (1 if k == "uav" else 0))
    data = write_csv(run, "fig10.csv", rows)
    claims = []
    for mode, r, c in runs:
        metric = "paper_deg" if mode == "paper mode" else "deg"
        what = "smaller of the two wrapped deviations" if metric == "paper_deg" else "deviation"
        d0, _ = _history_at(r.history, 0, "train", metric)
        claims.append(
            claim(
                f"{mode}: initial mean {what} (UAV 1, 2)",
                "about 90 deg",
                f"{', '.join(fmt(v) for v in d0)} deg",
                Between(75.0, 105.0, 60.0, 120.0, quantity="each UAV's deviation", unit="deg")
                if mode == "paper mode"
                else NotComparable(
                    "ours: an untrained classifier over the turn-limited candidates starts "
                    "near the current heading, not at a random one"
                ),
                d0,
                judged=max(d0, key=lambda v: abs(v - 90.0)),
            )
        )
        if c.generations >= 100:
            d100, g = _history_at(r.history, 100, "train", metric)
            claims.append(
                claim(
                    f"{mode}: training {what} after {g} generations",
                    "about 5 deg after 100 generations",
                    f"{', '.join(fmt(v) for v in d100)} deg",
                    AtMost(7.5, partly=15.0, quantity="the larger UAV deviation", unit="deg"),
                    d100,
                    judged=max(d100),
                )
            )
        dl, g = _history_at(r.history, c.generations, "test", metric)
        claims.append(
            claim(
                f"{mode}: held-out {what} after {g} generations",
                "below 1 deg after 10000 generations",
                f"{', '.join(fmt(v) for v in dl)} deg",
                AtMost(1.0, partly=3.0, quantity="the larger UAV deviation", unit="deg"),
                dl,
                judged=max(dl),
            )
        )
    notes = [
        "Deviation (train_deg, test_deg): mean |wrap(u_hat - u*)| of the decoded heading against "
        "the CRTO label on the training and the held-out split (aoaswarm.learning.train); for "
        "the paper mode the turn limit is lifted (labels over the full circle) and the paper's "
        "loss, the smaller of the deviations in the two angle ranges, is also recorded.",
        f"Paper mode: {pcfg.generations} CMA-ES generations on {run.settings.dataset_samples} "
        "configurations, 4 hidden layers of 12 units (sec. VI-B). Baselines on its test split: "
        f"keep heading {', '.join(fmt(v) for v in pres.baselines.get('keep_heading', []))} deg, "
        f"turn toward the emitter "
        f"{', '.join(fmt(v) for v in pres.baselines.get('toward_emitter', []))} deg.",
    ]
    if not imp:
        notes.append("The improved-mode row needs torch (pip install -e '.[train]'): skipped.")
    params = {
        "configurations": run.settings.dataset_samples,
        "paper": {
            "optimizer": pcfg.optimizer,
            "generations": pcfg.generations,
            "checkpoints": list(pcfg.checkpoints),
        },
    }
    if imp:
        params["improved"] = {"optimizer": imp[1].optimizer, "generations": imp[1].generations}
    return [
        Record(
            key="fig10",
            title="Fig. 10: mean deviation per generation, training and test sets",
            caption="The evolution of the deviation in training and testing phases of different "
            "UAVs. (a) UAV1. (b) UAV2.",
            image=img,
            data=data,
            claims=claims,
            params=params,
            notes=notes,
        )
    ]


# -- Fig. 11 ----------------------------------------------------------------------------------
def fig11(run) -> list[Record]:
    """Closed loop (M = 2) flying the paper-mode network of each checkpoint (and, when there
    are fewer than four checkpoints, the bundled improved-mode model as panel d)."""
    from ..learning import bundled_model_path
    from ..plots.sim import plot_paths

    res, cfg = training(run, 2, paper=True)
    # the panels show paths of one typical run: half the Monte Carlo runs suffice
    sc = run.scenario("paper-2uav", runs=max(4, run.settings.runs // 2))
    panels = [(g, checkpoint(run, 2, g), f"{g} generations") for g in cfg.checkpoints]
    bundled = bundled_model_path(2)
    if len(panels) < 4 and bundled is not None:
        panels.append((None, None, "bundled improved-mode model"))
    records = []
    for i, (g, path, label) in enumerate(panels[:4]):
        letter = "abcd"[i]
        sim = run.simulate(sc, "dcag", {"model": path} if path else {}, label=f"DCAG {label}")
        b = median_run(sim)
        fig, ax = figure(size=(6.0, 6.0))
        plot_paths(sim, run=b, ax=ax)
        what = "paper-mode DCAG after " if g is not None else "DCAG, "
        ax.set_title(f"({letter}) {what}{label} (run {int(sim.run_index[b])})")
        img = save_png(run, fig, f"fig11{letter}.png")
        data = paths_csv(
            run,
            f"fig11{letter}.csv",
            sim,
            [b],
            header=[f"DCAG network: {label}; median-error run of {sim.runs}"],
        )
        phi = np.rad2deg(sim.subtended[:, 0])
        dev = _history_at(res.history, g, "test", "paper_deg")[0] if g is not None else None
        paper_txt = {
            "a": "initial randomization: no ability to optimize the headings",
            "b": "100 iterations: begins to learn to adjust the headings",
            "c": "1000 iterations: the UAVs follow the target",
        }.get(letter, "10000 iterations: mean deviation below 1 deg, accuracy keeps improving")
        claims = [
            claim(
                "behaviour",
                paper_txt,
                f"final RMSE {fmt(sim.final_rmse)} m, median error "
                f"{fmt(median_error(sim)[-1])} m, final mean phi_12 {fmt(phi[-1])} deg",
                NotComparable("the paper describes a path picture, it gives no number"),
                [sim.final_rmse, float(phi[-1])],
            ),
        ]
        if dev is not None:
            claims.append(
                claim(
                    "held-out deviation of this network (paper's loss)",
                    "-",
                    f"{', '.join(fmt(v) for v in dev)} deg",
                    Measurement(),
                    dev,
                )
            )
        med = float(median_error(sim)[-1])
        if i == 0:
            med_first = med
        elif i == len(panels[:4]) - 1:
            claims.append(
                claim(
                    "accuracy improves with training",
                    "'the accuracy of target positioning is continuously improved'",
                    f"final median error {fmt(med)} m vs {fmt(med_first)} m with panel (a)'s "
                    f"network ({fmt(med / med_first)} x)",
                    AtMost(0.5, partly=0.9, quantity="final median error / panel (a)'s"),
                    [med, med_first],
                    judged=med / med_first if med_first > 0 else float("nan"),
                )
            )
        notes = []
        if g is None:
            notes.append(
                f"Panel (d) flies the bundled model ({_model_meta(bundled)}): this run "
                f"trained the paper-mode network for {cfg.generations} generations, not the "
                "paper's 10000."
            )
        records.append(
            Record(
                key=f"fig11{letter}",
                title=f"Fig. 11({letter}): DCAG closed loop after {label}",
                caption="The performance of deep neural network online using with different "
                "iterations. (a) Initial randomization. (b) 100 iterations. (c) 1000 iterations. "
                "(d) 10000 iterations.",
                image=img,
                data=data,
                claims=claims,
                notes=notes,
                params={
                    "runs": sim.runs,
                    "steps": sim.steps,
                    "model": Path(path).name if path else "bundled",
                    "shown_run": int(sim.run_index[b]),
                },
            )
        )
    return records


__all__ = ["checkpoint", "dataset", "dcag_model", "fig10", "fig11", "table1", "training"]
