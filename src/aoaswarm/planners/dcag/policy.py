"""Run-time DCAG policy: onnxruntime inference of the exported networks (no torch).

:class:`DCAGPolicy` loads an exported model, checks its metadata and maps local views to next
headings::

    policy = DCAGPolicy.load("dcag_m2.onnx")          # or bundled_policy(2)
    policy.check(n_uavs=2, context=context)           # ValueError when the envelope differs
    u_next = policy.decide(local_positions, local_headings, local_estimates)   # (B, M)

The features, the decoding (and, in :class:`~aoaswarm.planners.dcag.DCAGPlanner`, the safety
filter) run as compiled kernels (:mod:`aoaswarm.planners.dcag._kernels`, ``impl="numba"``, the
default) or as the numpy reference (``impl="numpy"``: :func:`~.features.encode_checked`,
:func:`~.features.decode`). The networks run on the compiled forward pass of :mod:`.forward`
for small batches and on onnxruntime for large ones (:attr:`DCAGPolicy.forward`; the same
bits either way).

The bundled models (``aoaswarm/models/dcag_m{M}.onnx``) are rebuilt by
``python -m aoaswarm.learning.bundle``.
"""

from __future__ import annotations

import threading
from importlib import resources
from pathlib import Path

import numpy as np

from ...errors import InputError
from .envelope import Envelope, differences
from .features import (
    PROXIMITY_STEPS,
    _turn_offsets,
    check_view,
    decode,
    encode_checked,
    full_view,
)
from .spec import PolicySpec, read_metadata_props, read_model_bytes

#: bundled model kind -> file name pattern (``aoaswarm/models/``)
BUNDLED = {"improved": "dcag_m{m}.onnx", "paper": "dcag_paper_m{m}.onnx"}
#: implementations of the steps around the network: compiled kernels or the numpy reference
IMPLS = ("numba", "numpy")


def check_impl(impl) -> str:
    """``impl`` if it is one of :data:`IMPLS` (``ValueError`` otherwise)."""
    if impl not in IMPLS:
        raise InputError(f"`impl` must be one of {IMPLS}, got {impl!r}")
    return impl


def bundled_model_path(n_uavs: int, kind: str = "improved") -> Path | None:
    """Path of the bundled ``kind`` model for ``n_uavs`` UAVs, or ``None`` when there is none."""
    if kind not in BUNDLED:
        raise InputError(f"`kind` must be one of {tuple(BUNDLED)}, got {kind!r}")
    p = resources.files("aoaswarm") / "models" / BUNDLED[kind].format(m=int(n_uavs))
    return Path(str(p)) if p.is_file() else None


def bundled_sizes(kind: str = "improved") -> list[int]:
    """Swarm sizes with a bundled ``kind`` model."""
    return [m for m in range(2, 65) if bundled_model_path(m, kind) is not None]


class DCAGPolicy:
    """An exported DCAG policy evaluated with onnxruntime (float32, CPU).

    Parameters
    ----------
    model : bytes
        Serialized ONNX model.
    source : str
        Where it came from (for messages).
    threads : int
        onnxruntime intra-op threads (1: best for the small per-step batches).
    """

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
        except Exception as exc:  # onnxruntime raises its own (Fail, InvalidProtobuf, ...)
            raise InputError(f"cannot load DCAG model {source}: {exc}") from exc
        props = dict(self._session.get_modelmeta().custom_metadata_map)
        self.metadata = read_metadata_props(props, source)
        self.spec = PolicySpec.from_dict(self.metadata["spec"])
        self.source = source
        inp, out = self._session.get_inputs(), self._session.get_outputs()
        want_in = [self.spec.n_uavs, self.spec.n_features]
        want_out = [self.spec.n_uavs, self.spec.n_outputs]
        if (
            len(inp) != 1
            or len(out) != 1
            or list(inp[0].shape[1:]) != want_in
            or list(out[0].shape[1:]) != want_out
        ):
            raise InputError(
                f"{source}: graph inputs/outputs do not match its metadata "
                f"(expected (batch, {want_in}) -> (batch, {want_out}))"
            )
        self._in, self._out = inp[0].name, out[0].name
        spec = self.spec
        # kernel parameters (see aoaswarm.planners.dcag._kernels)
        if spec.mode == "improved":
            k_prox = -1.0 / (PROXIMITY_STEPS * spec.step)
            prm = [1.0 / spec.r_high, spec.r_high, spec.r_low, spec.c_low, k_prox]
        else:
            prm = [1.0 / spec.r_high]
        self._prm = np.array(prm, dtype=np.float64)
        self._dec_off = np.ascontiguousarray(_turn_offsets(spec.u_max, spec.n_headings))
        self._dprm_plain = None
        self._dprm_safe = None  # (safety, packed parameters)
        self._local = threading.local()
        #: network evaluation: "onnxruntime", "compiled" (the forward pass of :mod:`.forward`,
        #: onnxruntime's batched outputs bit for bit) or "auto" (compiled up to
        #: :data:`.forward.COMPILED_MAX_MACS` multiply-adds per call, onnxruntime above);
        #: default :data:`.forward.DEFAULT_FORWARD`
        self.forward = _default_forward()
        self._model = model
        self._compiled = None

    @classmethod
    def load(cls, path, *, threads: int = 1) -> DCAGPolicy:
        """Load an ONNX file; a missing, corrupt or foreign file is a ``ValueError``."""
        return cls(read_model_bytes(path), source=str(Path(path)), threads=threads)

    @property
    def n_uavs(self) -> int:
        return self.spec.n_uavs

    @property
    def envelope(self) -> Envelope | None:
        """The envelope recorded by training (:mod:`.envelope`), ``None`` if there is none."""
        env = self.metadata.get("envelope")
        return None if env is None else Envelope.from_dict(env)

    def mismatch(self, wanted: Envelope) -> list[str]:
        """Fields where this model's envelope differs from ``wanted`` (empty: it may fly)."""
        env = self.envelope
        if env is None:
            return ["envelope: model none recorded (retrain it, or fly it unchecked: check=off)"]
        return differences(env, wanted)

    def check(self, n_uavs: int, context, **labels) -> None:
        """``ValueError`` naming each envelope field where the model differs from the swarm.

        ``labels``: ``criterion``, ``objective``, ``variance_term``, ``safety`` wanted (as
        :meth:`Envelope.from_context`).
        """
        diff = self.mismatch(Envelope.from_context(n_uavs, context, **labels))
        if diff:
            raise InputError(
                f"DCAG model {self.source} does not match the scenario: " + "; ".join(diff)
            )

    def outputs(self, features) -> np.ndarray:
        """Raw network outputs ``(B, M, O)`` (float64) for features ``(B, M, F)``."""
        x = np.ascontiguousarray(features, dtype=np.float32)
        if x.ndim != 3 or x.shape[1:] != (self.spec.n_uavs, self.spec.n_features):
            raise InputError(
                f"`features` must have shape (B, {self.spec.n_uavs}, {self.spec.n_features}), "
                f"got {x.shape}"
            )
        return self._run(x).astype(np.float64)

    def decide(self, local_positions, local_headings, local_estimates, *, impl="numba"):
        """Next headings ``(B, M)`` in the turn limit; agent ``a`` reads ``local_*[:, a]`` only.

        ``impl``: ``"numba"`` (compiled kernels) or ``"numpy"`` (the reference).
        """
        lp, lh, le = check_view(local_positions, local_headings, local_estimates)
        return self.decide_checked(lp, lh, le, impl=impl)

    def decide_checked(self, lp, lh, le, cis_lh=None, *, impl="numba") -> np.ndarray:
        """:meth:`decide` for views already validated by :func:`~.features.check_view`.

        ``impl="numpy"``: the features are built in float32 directly and the raw float32
        outputs go to :func:`~.features.decode` (``cis_lh``: ``cis(lh)`` if already computed);
        ``"numba"``: :meth:`decide_fast` without a safety filter. Either way the networks run
        as :attr:`forward` says.
        """
        if impl == "numba":
            return self.decide_fast(lp, lh, le)
        check_impl(impl)
        f = encode_checked(self.spec, lp, lh, le, dtype=np.float32, cis_lh=cis_lh)
        m = self.spec.n_uavs
        current = lh.reshape(lh.shape[0], m * m)[:, :: m + 1]  # own headings (diagonal)
        return decode(self.spec, self._run(f), current)

    def decide_fast(self, lp, lh, le, safety=None) -> np.ndarray:
        """Compiled-kernel decision for validated views (:mod:`._kernels`).

        ``safety``: ``(sprm, cand_off)`` from :func:`aoaswarm.planners.dcag.filter.safety_params`
        to apply the safety filter in the decoding kernel, or ``None``.
        """
        K = _KERNELS or _load_kernels()
        spec = self.spec
        b, m = lp.shape[:2]
        if m != spec.n_uavs:
            raise InputError(f"the view has {m} UAVs, the policy is for {spec.n_uavs}")
        f, cs = self._scratch(b)
        if spec.mode == "improved":
            K.encode_improved(lp, lh, le, self._prm, f, cs)
        else:
            K.encode_paper(lp, le, self._prm, f)
            if safety is not None:
                K.cis_into(lh.reshape(-1), cs[0].reshape(-1), cs[1].reshape(-1))
        out = self._run(f)
        u = np.empty((b, m))
        K.decide(out, lp, lh, le, cs, self._decide_params(safety), u)
        return u

    def _run(self, f) -> np.ndarray:
        """Raw float32 outputs for float32 features ``f`` by the chosen :attr:`forward`."""
        cf = self.compiled_for(f.shape[0] * f.shape[1])
        if cf is not None:
            return cf(f)
        return self._session.run([self._out], {self._in: f})[0]

    def compiled_for(self, rows: int):
        """The :class:`.forward.CompiledForward` that :attr:`forward` picks for ``rows``
        feature rows (runs x agents), or ``None`` for onnxruntime."""
        if self.forward == "onnxruntime":
            return None
        if self._compiled is None:
            from .forward import CompiledForward

            try:
                self._compiled = CompiledForward(self._model)
            except ValueError:  # another graph: onnxruntime only
                self._compiled = False
        cf = self._compiled
        if cf and (self.forward == "compiled" or rows * cf.macs_per_row <= _forward_max_macs()):
            return cf
        return None

    def warm_up(self, safety=None) -> None:
        """Load the kernels (compiled on the first use in an environment, then cached on
        disk) with one decision on a made-up view, so that no timed step pays for it."""
        m = self.n_uavs
        pos = np.stack([1000.0 * np.arange(m), np.zeros(m)], axis=-1)[None]
        view = full_view(pos, np.zeros((1, m)), np.array([[0.0, 5000.0]]))
        self.decide_fast(*check_view(*view), safety)

    def _scratch(self, batch: int):
        """Per-thread float32 feature and cos/sin buffers for a batch of ``batch`` runs."""
        s = getattr(self._local, "scratch", None)
        if s is None or s[0].shape[0] != batch:
            m = self.spec.n_uavs
            f = np.empty((batch, m, self.spec.n_features), dtype=np.float32)
            s = self._local.scratch = (f, np.empty((2, batch, m, m)))
        return s

    def _decide_params(self, safety) -> np.ndarray:
        """:func:`._kernels.decide_params` for ``safety`` (cached for the last one given)."""
        if safety is None:
            if self._dprm_plain is None:
                self._dprm_plain = _load_kernels().decide_params(
                    self.spec.head, self._dec_off, self.spec.u_max
                )
            return self._dprm_plain
        key = self._dprm_safe
        if key is None or key[0] is not safety:
            prm = _load_kernels().decide_params(
                self.spec.head, self._dec_off, self.spec.u_max, safety
            )
            key = self._dprm_safe = (safety, prm)
        return key[1]


_KERNELS = None


def _forward_max_macs() -> int:
    from .forward import COMPILED_MAX_MACS

    return COMPILED_MAX_MACS


def _default_forward() -> str:
    from .forward import DEFAULT_FORWARD

    return DEFAULT_FORWARD


def _load_kernels():
    """Import (and on first use compile or load from the cache) :mod:`._kernels`."""
    global _KERNELS
    from . import _kernels

    _KERNELS = _kernels
    return _kernels


def bundled_policy(n_uavs: int, *, kind: str = "improved", threads: int = 1) -> DCAGPolicy:
    """The bundled ``kind`` policy for ``n_uavs`` UAVs (``ValueError`` if none is bundled)."""
    p = bundled_model_path(n_uavs, kind)
    if p is None:
        have = ", ".join(map(str, bundled_sizes(kind))) or "none"
        raise InputError(
            f"no bundled {kind} DCAG model for {n_uavs} UAVs (bundled: M = {have}); train one "
            "with `aoaswarm dataset` + `aoaswarm train` and pass its path as the model"
        )
    return DCAGPolicy.load(p, threads=threads)
