"""Run-time DCAG policy: onnxruntime inference of the exported networks (no torch).

:class:`DCAGPolicy` loads an exported model, checks its metadata and maps local views to next
headings::

    policy = DCAGPolicy.load("dcag_m2.onnx")          # or bundled_policy(2)
    policy.check(n_uavs=2, context=context)           # ValueError when the swarm differs
    u_next = policy.decide(local_positions, local_headings, local_estimates)   # (B, M)

The bundled models (``aoaswarm/models/dcag_m{M}.onnx``) are rebuilt by
``python -m aoaswarm.learning.bundle``.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from .base import PolicySpec
from .export import read_metadata_props
from .features import check_view, decode, encode_checked

#: bundled model kind -> file name pattern (``aoaswarm/models/``)
BUNDLED = {"improved": "dcag_m{m}.onnx", "paper": "dcag_paper_m{m}.onnx"}


def bundled_model_path(n_uavs: int, kind: str = "improved") -> Path | None:
    """Path of the bundled ``kind`` model for ``n_uavs`` UAVs, or ``None`` when there is none."""
    if kind not in BUNDLED:
        raise ValueError(f"`kind` must be one of {tuple(BUNDLED)}, got {kind!r}")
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
            raise ValueError(f"cannot load DCAG model {source}: {exc}") from exc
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
            raise ValueError(
                f"{source}: graph inputs/outputs do not match its metadata "
                f"(expected (batch, {want_in}) -> (batch, {want_out}))"
            )
        self._in, self._out = inp[0].name, out[0].name

    @classmethod
    def load(cls, path, *, threads: int = 1) -> DCAGPolicy:
        """Load an ONNX file; a missing, corrupt or foreign file is a ``ValueError``."""
        p = Path(path)
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise ValueError(f"cannot read DCAG model {p}: {exc.strerror or exc}") from exc
        return cls(data, source=str(p), threads=threads)

    @property
    def n_uavs(self) -> int:
        return self.spec.n_uavs

    def check(self, n_uavs: int, context) -> None:
        """``ValueError`` if the model was made for another swarm size or envelope."""
        diff = self.spec.envelope_mismatch(n_uavs, context)
        if diff:
            raise ValueError(
                f"DCAG model {self.source} does not match the swarm: " + "; ".join(diff)
            )

    def outputs(self, features) -> np.ndarray:
        """Raw network outputs ``(B, M, O)`` (float64) for features ``(B, M, F)``."""
        x = np.ascontiguousarray(features, dtype=np.float32)
        if x.ndim != 3 or x.shape[1:] != (self.spec.n_uavs, self.spec.n_features):
            raise ValueError(
                f"`features` must have shape (B, {self.spec.n_uavs}, {self.spec.n_features}), "
                f"got {x.shape}"
            )
        return self._session.run([self._out], {self._in: x})[0].astype(np.float64)

    def decide(self, local_positions, local_headings, local_estimates) -> np.ndarray:
        """Next headings ``(B, M)`` in the turn limit; agent ``a`` reads ``local_*[:, a]`` only."""
        return self.decide_checked(*check_view(local_positions, local_headings, local_estimates))

    def decide_checked(self, lp, lh, le, cis_lh=None) -> np.ndarray:
        """:meth:`decide` for views already validated by :func:`~.features.check_view`.

        The features are built in float32 directly and the raw float32 outputs go to
        :func:`~.features.decode` (the same values as :meth:`decide` always gave).
        ``cis_lh``: ``cis(lh)`` if already computed (shared with the safety filter).
        """
        f = encode_checked(self.spec, lp, lh, le, dtype=np.float32, cis_lh=cis_lh)
        m = self.spec.n_uavs
        current = lh.reshape(lh.shape[0], m * m)[:, :: m + 1]  # own headings (diagonal)
        return decode(self.spec, self._session.run([self._out], {self._in: f})[0], current)


def bundled_policy(n_uavs: int, *, kind: str = "improved", threads: int = 1) -> DCAGPolicy:
    """The bundled ``kind`` policy for ``n_uavs`` UAVs (``ValueError`` if none is bundled)."""
    p = bundled_model_path(n_uavs, kind)
    if p is None:
        have = ", ".join(map(str, bundled_sizes(kind))) or "none"
        raise ValueError(
            f"no bundled {kind} DCAG model for {n_uavs} UAVs (bundled: M = {have}); train one "
            "with `aoaswarm dataset` + `aoaswarm train` and pass its path as the model"
        )
    return DCAGPolicy.load(p, threads=threads)
