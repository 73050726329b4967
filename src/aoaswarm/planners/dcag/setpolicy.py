r"""Size-independent DCAG policy (deep sets, DESIGN section 13): one model for any swarm size.

Agent ``a`` describes itself and every other agent ``j`` it hears in its own frame, rotated to
its bearing :math:`\varphi_a` toward its estimate :math:`\hat e_a` (complex numbers: positions
:math:`z`, directions :math:`e^{i\theta}`; :math:`w_j = (\hat e_a - z_j) / r_j` the unit vector
from UAV ``j`` toward the estimate, :math:`h_j = e^{i u_j}` its heading, :math:`\bar w_a` the
conjugate of the own one):

- own features (5): :math:`r_a / R_h`, :math:`\exp(-\max(r_a - R_l, 0) / (5 v_0 T))`,
  :math:`\Re, \Im (h_a \bar w_a)`, :math:`\arg(h_a \bar w_a) / \pi`;
- per neighbour (7): :math:`r_j / R_h`, :math:`\Re, \Im (w_j \bar w_a)` (where ``j`` sits),
  :math:`\Re, \Im (h_j \bar w_a)` (where it flies), :math:`\exp(-\max(d_{aj} - c_l, 0) /
  (5 v_0 T))` and :math:`d_{aj} / R_h` (:math:`d_{aj} = |z_j - z_a|`).

One shared encoder :math:`\phi` (two tanh layers) maps every neighbour row to a code, the codes
of the heard neighbours are pooled (``mean``, ``max``, ``sum`` or ``mean+max``: the
concatenation), and a head :math:`\rho` (two tanh layers) maps [own features, pooled code] to
logits over the ``n_headings`` candidate turns:

.. math:: \ell_a = \rho\big(x_a,\ \mathrm{pool}_{j \in H_a} \phi(y_{aj})\big), \qquad
          u_a(k+1) = u_a(k) + \mathrm{linspace}(-u_{max}, u_{max}, n)[\arg\max \ell_a].

The pooled code does not depend on the number or order of the neighbours, so one network
flies any ``M``, a swarm that lost a UAV, and an agent that hears only some of the others
(``heard``; an agent that hears nobody decides from its own features, the pooled code zero).
The ONNX graph takes ``own (A, 5)``, ``neighbours (A, K, 7)`` and ``mask (A, K)`` with both
``A`` (agents x runs) and ``K`` (neighbour slots) dynamic; onnxruntime runs it, no torch,
or (:attr:`SetPolicy.forward`) the compiled pass of :mod:`._set_forward` with the weights
read from that graph.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ...core.angles import wrap_pi
from ...errors import InputError
from .envelope import Envelope, differences
from .features import PROXIMITY_STEPS, check_view
from .spec import read_model_bytes

#: ``kind`` of a size-independent policy's metadata
SET_KIND = "aoaswarm-dcag-set-policy"
SET_FORMAT = 1
POOLINGS = ("mean", "max", "sum", "mean+max")
N_OWN = 5
N_NEIGHBOUR = 7
#: swarm sizes a bundled size-independent model is checked for
SIZES = tuple(range(2, 13))
#: choices of :attr:`SetPolicy.forward`
FORWARDS = ("onnxruntime", "compiled", "auto")
#: what :class:`SetPolicy` uses by default: the compiled pass, whose logits equal
#: onnxruntime's bit for bit (:mod:`._set_forward`), so the decisions are the same and do not
#: depend on how many runs share a batch; onnxruntime stays the reference
DEFAULT_FORWARD = "compiled"
#: multiply-adds per call up to which ``forward="auto"`` takes the compiled pass: unbounded,
#: the compiled pass was faster than onnxruntime at every measured batch (1.16-4.7x, up to
#: 4096 runs x M = 8, 1.5e9 multiply-adds; BENCHMARKS.md, dcag)
COMPILED_MAX_MACS = 10**15


@dataclass(frozen=True)
class SetPolicySpec:
    """Shape and feature constants of a size-independent policy."""

    encoder: tuple[int, ...] = field(default=(64, 64))
    head: tuple[int, ...] = field(default=(64, 64))
    pooling: str = "mean+max"
    u_max: float = float(np.deg2rad(15.0))
    n_headings: int = 31
    r_low: float = 1000.0
    r_high: float = 20000.0
    c_low: float = 200.0
    step: float = 100.0

    def __post_init__(self):
        if self.pooling not in POOLINGS:
            raise InputError(f"`pooling` must be one of {POOLINGS}, got {self.pooling!r}")
        object.__setattr__(self, "encoder", tuple(int(h) for h in self.encoder))
        object.__setattr__(self, "head", tuple(int(h) for h in self.head))
        if not self.encoder or not self.head or min(self.encoder + self.head) < 1:
            raise InputError("`encoder` and `head` need at least one layer of >= 1 unit")
        if int(self.n_headings) < 2:
            raise InputError(f"`n_headings` must be >= 2, got {self.n_headings}")

    @property
    def pooled_width(self) -> int:
        return self.encoder[-1] * (2 if self.pooling == "mean+max" else 1)

    @property
    def turn_offsets(self) -> np.ndarray:
        return np.linspace(-self.u_max, self.u_max, int(self.n_headings))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["encoder"], d["head"] = list(self.encoder), list(self.head)
        return d

    @classmethod
    def from_context(cls, context, **kw) -> SetPolicySpec:
        c = context.constraints
        return cls(
            u_max=c.u_max,
            n_headings=context.n_headings,
            r_low=c.r_low,
            r_high=c.r_high,
            c_low=c.c_low,
            step=context.speed * context.dt,
            **kw,
        )


def set_features(spec: SetPolicySpec, lp, lh, le, heard=None, dtype=np.float64):
    """Own rows ``(B, M, 5)``, neighbour rows ``(B, M, M-1, 7)`` and mask ``(B, M, M-1)``.

    Inputs are the local views of :func:`~.features.check_view` (float64, contiguous);
    neighbour slot ``k`` of agent ``a`` is UAV ``j = k + (k >= a)`` (the others in index
    order). ``heard`` ``(B, M, M)`` bool: agent ``a`` hears UAV ``j`` (default all).
    """
    b, m = lp.shape[:2]
    zp = lp.view(np.complex128)[..., 0]  # (B, M, M)
    dz = le.view(np.complex128) - zp  # estimate of a minus UAV j
    r = np.abs(dz)
    w = dz / np.where(r > 0, r, 1.0)
    h = np.exp(1j * lh)
    idx = np.arange(m)
    own_w = w[:, idx, idx][..., None]  # (B, M, 1)
    rel_w = w * own_w.conj()
    rel_h = h * own_w.conj()
    k = -1.0 / (PROXIMITY_STEPS * spec.step)
    d = np.abs(zp - zp[:, idx, idx][..., None])
    own = np.empty((b, m, N_OWN))
    ra = r[:, idx, idx]
    own[..., 0] = ra / spec.r_high
    own[..., 1] = np.exp(k * np.maximum(ra - spec.r_low, 0.0))
    oh = rel_h[:, idx, idx]
    own[..., 2], own[..., 3] = oh.real, oh.imag
    own[..., 4] = np.angle(oh) / np.pi
    nb = np.empty((b, m, m, N_NEIGHBOUR))
    nb[..., 0] = r / spec.r_high
    nb[..., 1], nb[..., 2] = rel_w.real, rel_w.imag
    nb[..., 3], nb[..., 4] = rel_h.real, rel_h.imag
    nb[..., 5] = np.exp(k * np.maximum(d - spec.c_low, 0.0))
    nb[..., 6] = d / spec.r_high
    others = ~np.eye(m, dtype=bool)
    nbr = nb[:, others].reshape(b, m, m - 1, N_NEIGHBOUR)
    if heard is None:
        mask = np.ones((b, m, m - 1))
    else:
        mask = np.asarray(heard, dtype=bool)[:, others].reshape(b, m, m - 1).astype(np.float64)
    return own.astype(dtype), nbr.astype(dtype), mask.astype(dtype)


#: file name of the bundled size-independent model (``aoaswarm/models/``)
BUNDLED_SET = "dcag_set.onnx"


def bundled_set_path() -> Path | None:
    """Path of the bundled size-independent model, or ``None``."""
    from importlib import resources

    p = resources.files("aoaswarm") / "models" / BUNDLED_SET
    return Path(str(p)) if p.is_file() else None


def load_policy(path, *, threads: int = 1):
    """A :class:`~.policy.DCAGPolicy` or :class:`SetPolicy`, whichever ``path`` holds."""
    from .policy import DCAGPolicy

    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read DCAG model {p}: {exc.strerror or exc}") from exc
    try:
        return DCAGPolicy(data, source=str(p), threads=threads)
    except ValueError as exc:
        if SET_KIND not in str(exc):
            raise
    return SetPolicy(data, source=str(p), threads=threads)


def read_set_metadata(props: dict, source) -> dict:
    raw = props.get("aoaswarm")
    if raw is None:
        raise InputError(f"{source} is not an aoaswarm DCAG model (no 'aoaswarm' metadata)")
    meta = json.loads(raw)
    if meta.get("kind") != SET_KIND or meta.get("format") != SET_FORMAT:
        raise InputError(f"{source} is not a size-independent DCAG model of format {SET_FORMAT}")
    return meta


class SetPolicy:
    """An exported size-independent policy, evaluated with onnxruntime (float32, CPU) or
    the compiled forward pass (:attr:`forward`)."""

    #: no fixed swarm size
    n_uavs = None

    def __init__(self, model: bytes, *, source: str = "<bytes>", threads: int = 1):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 4
        try:
            self._session = ort.InferenceSession(
                model, sess_options=opts, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime's own exception types
            raise InputError(f"cannot load DCAG model {source}: {exc}") from exc
        props = dict(self._session.get_modelmeta().custom_metadata_map)
        self.metadata = read_set_metadata(props, source)
        s = dict(self.metadata["spec"])
        self.spec = SetPolicySpec(**{**s, "encoder": tuple(s["encoder"]), "head": tuple(s["head"])})
        self.source = source
        self._off = self.spec.turn_offsets
        self._dprm = None  # (safety key, packed params of _kernels.decide)
        self._model = model
        self._compiled = None  # SetCompiledForward, False for a graph it refuses
        self.forward = DEFAULT_FORWARD

    @property
    def forward(self) -> str:
        """Network evaluation: ``"onnxruntime"`` (the reference), ``"compiled"`` (the
        forward pass of :mod:`._set_forward`; onnxruntime if it refuses the graph) or
        ``"auto"`` (compiled up to :data:`COMPILED_MAX_MACS` multiply-adds per call, then
        onnxruntime; the same logits either way). Default :data:`DEFAULT_FORWARD`."""
        return self._forward

    @forward.setter
    def forward(self, value: str) -> None:
        if value not in FORWARDS:
            raise InputError(f"`forward` must be one of {FORWARDS}, got {value!r}")
        self._forward = value

    def compiled_forward(self):
        """The :class:`~._set_forward.SetCompiledForward` of this model, or ``None`` where
        it refuses the graph (built on first use)."""
        if self._compiled is None:
            from ._set_forward import SetCompiledForward

            try:
                self._compiled = SetCompiledForward(self._model)
            except ValueError:  # another graph: onnxruntime only
                self._compiled = False
        return self._compiled or None

    def compiled_for(self, rows: int, slots: int):
        """The :class:`~._set_forward.SetCompiledForward` that :attr:`forward` picks for
        ``rows`` agents (runs x agents) with ``slots`` neighbour slots, or ``None`` for
        onnxruntime."""
        if self._forward == "onnxruntime":
            return None
        cf = self.compiled_forward()
        if cf is not None and (
            self._forward == "compiled" or cf.macs(rows, slots) <= COMPILED_MAX_MACS
        ):
            return cf
        return None

    def network(self, own, nbr, mask) -> np.ndarray:
        """Logits ``(B, M, n)`` float32 of ``own (B, M, 5)``, ``nbr (B, M, K, 7)``,
        ``mask (B, M, K)`` float32 by the chosen :attr:`forward`."""
        b, m, k = mask.shape
        cf = self.compiled_for(b * m, k)
        if cf is not None:
            return cf(own, nbr, mask)
        n = b * m
        out = self._ort(own.reshape(n, N_OWN), nbr.reshape(n, k, N_NEIGHBOUR), mask.reshape(n, k))
        return out.reshape(b, m, -1)

    @classmethod
    def load(cls, path, *, threads: int = 1) -> SetPolicy:
        return cls(read_model_bytes(path), source=str(Path(path)), threads=threads)

    @property
    def envelope(self) -> Envelope | None:
        env = self.metadata.get("envelope")
        return None if env is None else Envelope.from_dict(env)

    def mismatch(self, wanted: Envelope) -> list[str]:
        """Envelope differences (the swarm size is free within :data:`SIZES`)."""
        env = self.envelope
        if env is None:
            return ["envelope: model none recorded (retrain it, or fly it unchecked: check=off)"]
        out = differences(env, wanted)
        if wanted.n_uavs is not None and wanted.n_uavs > max(SIZES):
            out.append(f"n_uavs: model 2..{max(SIZES)}, scenario {wanted.n_uavs}")
        return out

    def logits(self, own, nbr, mask) -> np.ndarray:
        """Network outputs ``(A, n_headings)`` for rows ``(A, 5)``, ``(A, K, 7)``, ``(A, K)``
        (by the chosen :attr:`forward`)."""
        own, nbr, mask = (np.ascontiguousarray(v, dtype=np.float32) for v in (own, nbr, mask))
        return self.network(own[None], nbr[None], mask[None])[0]

    def _ort(self, own, nbr, mask) -> np.ndarray:
        """onnxruntime's logits ``(A, n)`` of rows ``(A, 5)``, ``(A, K, 7)``, ``(A, K)``."""
        feeds = {
            "own": np.ascontiguousarray(own, dtype=np.float32),
            "neighbours": np.ascontiguousarray(nbr, dtype=np.float32),
            "mask": np.ascontiguousarray(mask, dtype=np.float32),
        }
        return self._session.run(["logits"], feeds)[0]

    def decide(self, local_positions, local_headings, local_estimates, heard=None):
        """Next headings ``(B, M)``; agent ``a`` reads ``local_*[:, a]`` and ``heard[:, a]``."""
        lp, lh, le = check_view(local_positions, local_headings, local_estimates)
        return self.decide_checked(lp, lh, le, heard)

    def decide_checked(self, lp, lh, le, heard=None) -> np.ndarray:
        m = lp.shape[1]
        own, nbr, mask = set_features(self.spec, lp, lh, le, heard, dtype=np.float32)
        out = self.network(own, nbr, mask)
        turn = self._off[np.argmax(out, axis=-1)]
        idx = np.arange(m)
        return wrap_pi(lh[:, idx, idx] + turn)  # = the compiled decoding, bit for bit

    def decide_fast(self, lp, lh, le, heard=None, safety=None) -> np.ndarray:
        """Compiled decision for validated views: the features of :mod:`._set_kernel`,
        onnxruntime, then the decoding and (``safety``: ``(sprm, cand_off)`` of
        :func:`~.filter.safety_params`) the one-step filter of :func:`._kernels.decide`; the
        same decisions as :meth:`decide_checked` followed by :func:`~.filter.safety_filter`.
        """
        from . import _kernels as K
        from ._set_kernel import set_features_into

        b, m = lp.shape[:2]
        own = np.empty((b, m, N_OWN), dtype=np.float32)
        nbr = np.empty((b, m, max(m - 1, 0), N_NEIGHBOUR), dtype=np.float32)
        mask = np.empty((b, m, max(m - 1, 0)), dtype=np.float32)
        use = heard is not None
        hd = np.ascontiguousarray(heard, dtype=bool) if use else np.ones((1, 1, 1), dtype=bool)
        set_features_into(lp, lh, le, hd, use, self._kprm, own, nbr, mask)
        out = self.network(own, nbr, mask)
        cs = np.empty((2, b, m, m))
        if safety is not None:
            K.cis_into(lh.reshape(-1), cs[0].reshape(-1), cs[1].reshape(-1))
        key = None if safety is None else (safety[0].tobytes(), safety[1].tobytes())
        if self._dprm is None or self._dprm[0] != key:
            self._dprm = (key, K.decide_params("classes", self._off, self.spec.u_max, safety))
        u = np.empty((b, m))
        K.decide(out, lp, lh, le, cs, self._dprm[1], u)
        return u

    @property
    def _kprm(self) -> np.ndarray:
        s = self.spec
        return np.array([s.r_high, s.r_low, s.c_low, -1.0 / (PROXIMITY_STEPS * s.step)])

    def warm_up(self, safety=None) -> None:
        """One decision on a made-up view (loads onnxruntime and the compiled kernels)."""
        pos = np.array([[[0.0, 0.0], [1000.0, 0.0]]])
        from .features import full_view

        view = check_view(*full_view(pos, np.zeros((1, 2)), np.array([[0.0, 5000.0]])))
        self.decide_checked(*view)
        self.decide_fast(*view, safety=safety)
