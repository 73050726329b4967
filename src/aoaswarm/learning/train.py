r"""Offline training of the per-UAV DCAG networks: Adam (gradient) or CMA-ES (evolution).

One *generation* is one epoch of minibatch Adam, or one ask/tell step of CMA-ES (one
independent CMA-ES per UAV, as the paper trains one network per UAV). After every generation
the mean heading deviation

.. math:: \bar\delta = \frac{1}{N}\sum_n |\mathrm{wrap}_\pi(\hat u_n - u^*_n)| \quad [\deg]

of the decoded next heading :math:`\hat u` (what the UAV would fly) against the CRTO label
:math:`u^*` is recorded per UAV on the training and the test split (the paper's Fig. 10),
beside two baselines: keep the current heading, and turn toward the emitter at the turn limit.

Checkpoints (``STEM.gen{G}.onnx`` + ``.json`` + ``.state.npz``: optimizer state and history as
plain arrays, never pickles) can be resumed. Adam resumes exactly (moments restored, the
shuffling of epoch ``g`` is drawn from ``SeedSequence(seed, spawn_key=(1, g))``, the learning
rate is a fixed cosine schedule of the generation). CMA-ES resumes from the saved mean and
step size with a fresh covariance (the ``cma`` package state is not serializable without
pickle).
"""

from __future__ import annotations

import contextlib
import itertools
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..core.angles import dual_deviation, wrap_pi
from ..dynamics.kinematics import clip_turn
from ..errors import InputError
from ..planners.dcag.envelope import Envelope
from ..planners.dcag.features import decode, full_view, own_bearing
from .base import MLPWeights, PolicySpec, mlp_forward, population_forward
from .dataset import HeadingDataset
from .export import build_metadata, dataset_envelope, load_weights, save_policy

OPTIMIZERS = ("adam", "cmaes")


@dataclass(frozen=True)
class TrainConfig:
    """Training options (see the module docstring).

    ``cma_diagonal``: separable CMA-ES (diagonal covariance, no eigendecompositions); default
    (None) for networks of more than 1000 parameters per UAV.
    """

    optimizer: str = "adam"
    generations: int = 100
    checkpoints: tuple[int, ...] = ()
    seed: int = 0
    test_fraction: float = 0.2
    batch_size: int = 256
    lr: float = 3e-3
    popsize: int | None = None
    sigma0: float = 0.3
    fitness_rows: int = 4096
    eval_rows: int = 20000
    threads: int = 1
    cma_diagonal: bool | None = None

    def __post_init__(self):
        if self.optimizer not in OPTIMIZERS:
            raise InputError(f"`optimizer` must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if int(self.generations) < 0:
            raise InputError(f"`generations` must be >= 0, got {self.generations}")
        if any(int(c) < 0 for c in self.checkpoints):
            raise InputError(f"`checkpoints` must be >= 0, got {self.checkpoints}")
        object.__setattr__(self, "checkpoints", tuple(sorted({int(c) for c in self.checkpoints})))
        for name in ("batch_size", "fitness_rows", "eval_rows", "threads"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"`{name}` must be >= 1, got {getattr(self, name)}")
        if not (self.lr > 0 and self.sigma0 > 0):
            raise InputError("`lr` and `sigma0` must be positive")
        if self.popsize is not None and int(self.popsize) < 2:
            raise InputError(f"`popsize` must be >= 2, got {self.popsize}")


@dataclass
class TrainResult:
    """Outcome of :func:`train`."""

    weights: MLPWeights
    spec: PolicySpec
    history: list[dict]
    baselines: dict
    generation: int
    data_hash: str
    checkpoints: list[str] = field(default_factory=list)
    #: envelope of the training labels (:func:`~.export.dataset_envelope`), as a dict
    envelope: dict | None = None

    def final(self) -> dict:
        """Deviation [deg] per UAV of the last generation on both splits."""
        rows = [h for h in self.history if h["generation"] == self.generation]
        keys = [k for k in _HISTORY_KEYS[2:] if rows and k in rows[0]]
        return {k: [h[k] for h in rows] for k in keys}

    def metadata(self, config: TrainConfig) -> dict:
        env = None if self.envelope is None else Envelope.from_dict(self.envelope)
        return build_metadata(
            self.spec,
            data_hash=self.data_hash,
            envelope=env,
            training={
                "optimizer": config.optimizer,
                "generation": self.generation,
                "config": asdict(config),
                **self.final(),
                "baselines_test_deg": self.baselines,
            },
        )


# -- evaluation -------------------------------------------------------------------------------
def deviation_deg(spec: PolicySpec, outputs, current, labels) -> np.ndarray:
    """Mean absolute wrapped deviation [deg] per UAV of decoded outputs vs labels, ``(M,)``."""
    pred = decode(spec, outputs, current)
    return np.rad2deg(np.abs(wrap_pi(pred - labels)).mean(axis=0))


def eval_spec(spec: PolicySpec, dataset: HeadingDataset) -> PolicySpec:
    """The spec deviations are measured with: on paper-style data (labels over the full
    circle) the turn limit is lifted, so the heading the network *asks for* is compared."""
    if dataset.metadata.get("config", {}).get("turn_limited", True):
        return spec
    return replace(spec, u_max=float(np.pi))


def baselines(spec: PolicySpec, dataset: HeadingDataset) -> dict:
    """Deviation [deg] per UAV of "keep current heading" and "turn toward the emitter" (at
    the turn limit; straight at it on paper-style data)."""
    spec = eval_spec(spec, dataset)
    h, lab = dataset.headings, dataset.labels
    lp, _, le = full_view(dataset.positions, h, dataset.estimates)
    toward = clip_turn(h, own_bearing(lp, le), u_max=spec.u_max)
    dev = lambda u: np.rad2deg(np.abs(wrap_pi(u - lab)).mean(axis=0)).tolist()  # noqa: E731
    return {"keep_heading": dev(h), "toward_emitter": dev(toward)}


def evaluate(weights: MLPWeights, spec: PolicySpec, dataset: HeadingDataset) -> np.ndarray:
    """Mean deviation [deg] per UAV of a network on a dataset (float64 reference forward)."""
    out = mlp_forward(weights, dataset.features(spec))
    return deviation_deg(eval_spec(spec, dataset), out, dataset.headings, dataset.labels)


def _np_loss(spec, out, target):
    """Per-candidate loss for CMA-ES: ``out`` (P, N, O), ``target`` (N, ...) -> (P,)."""
    if spec.head == "dual":
        d = np.minimum(np.abs(out[..., 0] - target[:, 0]), np.abs(out[..., 1] - target[:, 1]))
        return d.mean(axis=1)
    if spec.head == "classes":
        mx = out.max(axis=-1, keepdims=True)
        lse = np.log(np.exp(out - mx).sum(-1)) + mx[..., 0]
        picked = np.take_along_axis(out, target[None, :, None], axis=-1)[..., 0]
        return (lse - picked).mean(axis=1)
    return ((out - target) ** 2).sum(-1).mean(axis=1)


def _unflatten(sizes, X):
    """Population matrix ``(P, n_params)`` -> per-layer weights and biases."""
    ws, bs, i = [], [], 0
    for n_in, n_out in itertools.pairwise(sizes):
        ws.append(X[:, i : i + n_in * n_out].reshape(-1, n_in, n_out))
        i += n_in * n_out
        bs.append(X[:, i : i + n_out])
        i += n_out
    return ws, bs


class _PrivateGlobalRNG:
    """The cma package seeds and draws from numpy's *global* generator. This swaps in a
    private global state around each use (and the caller's back afterwards), so training
    neither disturbs nor depends on the caller's use of ``np.random``."""

    def __init__(self):
        self.state = None

    @contextlib.contextmanager
    def active(self):
        outer = np.random.get_state()  # noqa: NPY002
        if self.state is not None:
            np.random.set_state(self.state)  # noqa: NPY002
        try:
            yield
        finally:
            self.state = np.random.get_state()  # noqa: NPY002
            np.random.set_state(outer)  # noqa: NPY002


# -- training ---------------------------------------------------------------------------------
class _Recorder:
    def __init__(self, spec, train_set, test_set, eval_rows, history, dev_spec):
        self.spec, self.dev_spec = spec, dev_spec
        sub = train_set.subset(np.arange(min(eval_rows, train_set.n_configs)))
        self.sets = {
            "train": (sub.features(spec), sub.headings, sub.labels),
            "test": (test_set.features(spec), test_set.headings, test_set.labels),
        }
        self.history = history

    def __call__(self, g, weights, losses=None):
        dev, paper = {}, {}
        for k, (f, h, lab) in self.sets.items():
            out = mlp_forward(weights, f)
            dev[k] = deviation_deg(self.dev_spec, out, h, lab)
            if self.spec.head == "dual":
                paper[k] = np.rad2deg(dual_deviation(out, lab).mean(axis=0))
        for a in range(self.spec.n_uavs):
            row = {
                "generation": int(g),
                "uav": a,
                "train_deg": float(dev["train"][a]),
                "test_deg": float(dev["test"][a]),
            }
            for k, v in paper.items():
                row[f"{k}_paper_deg"] = float(v[a])
            if losses is not None:
                row["loss"] = float(losses[a])
            self.history.append(row)
        return dev


_HISTORY_KEYS = ("generation", "uav", "train_deg", "test_deg", "train_paper_deg", "test_paper_deg")


def _history_arrays(history):
    keys = [k for k in _HISTORY_KEYS if history and k in history[0]]
    return {f"history_{k}": np.array([h[k] for h in history]) for k in keys}


def _history_from(state):
    keys = [k for k in _HISTORY_KEYS if f"history_{k}" in state]
    if "generation" not in keys:
        return []
    n = len(state["history_generation"])
    conv = {k: (int if k in ("generation", "uav") else float) for k in keys}
    return [{k: conv[k](state[f"history_{k}"][i]) for k in keys} for i in range(n)]


def checkpoint_path(stem, generation: int) -> Path:
    """``STEM.gen{G}.onnx`` for an output ``STEM.onnx`` (or a bare stem)."""
    stem = Path(stem)
    base = stem.with_suffix("") if stem.suffix == ".onnx" else stem
    return base.with_name(f"{base.name}.gen{int(generation)}.onnx")


def train(
    dataset: HeadingDataset,
    spec: PolicySpec,
    config: TrainConfig,
    *,
    checkpoint_stem=None,
    resume=None,
    progress: bool = False,
) -> TrainResult:
    """Train the ``M`` networks of ``spec`` on ``dataset``.

    Parameters
    ----------
    dataset : HeadingDataset
        Split into train/test by ``config.test_fraction`` with ``config.seed``.
    spec : PolicySpec
        Architecture and features (ignored when resuming: the checkpoint's spec is used).
    config : TrainConfig
    checkpoint_stem : path, optional
        Where checkpoints go (``STEM.gen{G}.onnx``); needed when ``config.checkpoints`` is set.
    resume : path, optional
        A checkpoint written by this function; training continues at its generation + 1.
    progress : bool
        tqdm progress bar on stderr.
    """
    from .._progress import progress_bar as tqdm  # live on a terminal, slow in a log

    if dataset.n_uavs != spec.n_uavs:
        raise InputError(f"dataset has {dataset.n_uavs} UAVs, the spec {spec.n_uavs}")
    if config.checkpoints and checkpoint_stem is None:
        raise InputError("`checkpoint_stem` is required when `checkpoints` are requested")
    data_hash = dataset.data_hash()
    train_set, test_set = dataset.split(config.test_fraction, config.seed)
    history: list[dict] = []
    state: dict = {}
    start = 0
    if resume is not None:
        weights, spec, meta = load_weights(resume)
        tr = meta.get("training") or {}
        if meta.get("data_hash") != data_hash:
            raise InputError(f"checkpoint {resume} was trained on other data (hash mismatch)")
        if tr.get("optimizer") != config.optimizer:
            raise InputError(
                f"checkpoint {resume} was trained with {tr.get('optimizer')!r}, "
                f"not {config.optimizer!r}"
            )
        start = int(tr["generation"])
        state_file = Path(resume).with_suffix(".state.npz")
        if state_file.is_file():
            with np.load(state_file) as z:
                state = {k: z[k] for k in z.files}
            history = [h for h in _history_from(state) if h["generation"] <= start]
    else:
        init_rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(0,)))
        weights = MLPWeights.init(spec, init_rng)
    if dataset.n_uavs != spec.n_uavs:
        raise InputError(f"dataset has {dataset.n_uavs} UAVs, the checkpoint {spec.n_uavs}")
    base = baselines(spec, test_set)
    record = _Recorder(
        spec, train_set, test_set, config.eval_rows, history, eval_spec(spec, dataset)
    )
    envelope = (
        dataset_envelope(dataset.metadata).to_dict() if "context" in dataset.metadata else None
    )
    result = TrainResult(weights, spec, history, base, start, data_hash, envelope=envelope)
    if start == 0 and not history:
        record(0, weights)
        if 0 in config.checkpoints:
            _save_checkpoint(result, config, checkpoint_stem, {})
    bar = tqdm(
        total=config.generations,
        initial=min(start, config.generations),
        disable=not progress,
        desc=f"{config.optimizer} M={spec.n_uavs}",
        unit="gen",
    )
    step = _adam_steps if config.optimizer == "adam" else _cmaes_steps
    for g, new, losses, opt_state in step(train_set, spec, config, weights, start, state):
        result.weights, result.generation = new, g
        dev = record(g, new, losses)
        bar.update(1)
        bar.set_postfix(train=f"{dev['train'].mean():.2f}", test=f"{dev['test'].mean():.2f}")
        if g in config.checkpoints:
            _save_checkpoint(result, config, checkpoint_stem, opt_state())
    bar.close()
    return result


def _save_checkpoint(result: TrainResult, config, stem, opt_state: dict):
    path = checkpoint_path(stem, result.generation)
    save_policy(path, result.weights, result.spec, result.metadata(config))
    np.savez(path.with_suffix(".state.npz"), **opt_state, **_history_arrays(result.history))
    result.checkpoints.append(str(path))


def _adam_steps(train_set, spec, config, weights, start, state):
    import torch

    from .model import StackedMLP, as_tensor, loss_per_uav

    torch.set_num_threads(int(config.threads))
    model = StackedMLP(weights)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    if any(k.startswith("adam.") for k in state):
        sd = opt.state_dict()
        for idx in range(len(list(model.parameters()))):
            sd["state"][idx] = {
                name: torch.as_tensor(state[f"adam.{idx}.{name}"])
                for name in ("step", "exp_avg", "exp_avg_sq")
            }
        opt.load_state_dict(sd)
    x = as_tensor(spec, train_set.features(spec))
    y = as_tensor(spec, train_set.targets(spec))
    n = x.shape[0]

    def opt_state():
        out = {}
        for idx, st in opt.state_dict()["state"].items():
            for name, val in st.items():
                out[f"adam.{idx}.{name}"] = np.asarray(val.detach().cpu().numpy())
        return out

    for g in range(start + 1, config.generations + 1):
        lr = config.lr * 0.5 * (1.0 + np.cos(np.pi * (g - 1) / max(config.generations, 1)))
        for group in opt.param_groups:
            group["lr"] = float(max(lr, 0.02 * config.lr))
        perm = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(1, g)))
        perm = torch.as_tensor(perm.permutation(n))
        total = torch.zeros(spec.n_uavs)
        for i in range(0, n, config.batch_size):
            idx = perm[i : i + config.batch_size]
            per_uav = loss_per_uav(spec, model(x[idx]), y[idx])
            opt.zero_grad(set_to_none=True)
            per_uav.sum().backward()
            opt.step()
            total += per_uav.detach() * len(idx)
        yield g, model.to_weights(), (total / n).numpy(), opt_state


def _cmaes_steps(train_set, spec, config, weights, start, state):
    import cma

    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(2,)))
    rows = rng.permutation(train_set.n_configs)[: config.fitness_rows]
    fit = train_set.subset(np.sort(rows))
    feats = fit.features(spec)
    tgt = fit.targets(spec)
    sizes = spec.layer_sizes
    m = spec.n_uavs
    sigmas = state.get("cmaes.sigma", np.full(m, config.sigma0))
    private = _PrivateGlobalRNG()
    with private.active():
        es = []
        for a in range(m):
            opts = {
                "seed": int(config.seed) * 1009 + a + 1 + start,
                "verbose": -9,
                "verb_log": 0,
                "verb_disp": 0,
                "CMA_diagonal": (
                    weights.n_params() > 1000
                    if config.cma_diagonal is None
                    else config.cma_diagonal
                ),
            }
            if config.popsize:
                opts["popsize"] = int(config.popsize)
            es.append(cma.CMAEvolutionStrategy(weights.flat(a), float(sigmas[a]), opts))
    for g in range(start + 1, config.generations + 1):
        losses = np.empty(m)
        with private.active():
            for a in range(m):
                X = np.asarray(es[a].ask())
                ws, bs = _unflatten(sizes, X)
                out = population_forward(ws, bs, feats[:, a], spec.activation)
                f = _np_loss(spec, out, tgt[:, a])
                es[a].tell(list(X), f.tolist())
                weights = weights.with_flat(a, es[a].mean)
                losses[a] = f.min()
        sig = np.array([e.sigma for e in es])
        yield g, weights, losses, lambda sig=sig: {"cmaes.sigma": sig}
