"""``model=auto``: a DCAG policy for the scenario's envelope, bundled, cached or trained now.

:func:`auto_policy` looks, in order, for

1. the bundled model for the swarm size, then the bundled size-independent one, if its
   envelope (:mod:`.envelope`) is the scenario's;
2. a model in the cache folder (:func:`cache_dir`) under the envelope's key;
3. otherwise it trains one (CRTO-labelled dataset for the envelope, then the network; a
   progress bar and a time estimate on stderr) and stores it there (ONNX + JSON metadata,
   written to a temporary name and renamed, so a crashed run leaves no half file).

The cache folder is ``$AOASWARM_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/aoaswarm/dcag``
(``~/.cache/aoaswarm/dcag`` without it); the planner option ``cache_dir`` overrides both.

Training lives above the planners (:mod:`aoaswarm.learning`); this module reaches it through
one named entry point (:data:`TRAINER`, resolved when a model must be trained, as the planner
registry resolves planners), so importing or flying a policy never imports the training
package and ``planners`` keeps no import of ``learning``.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from importlib import import_module
from pathlib import Path

from ...core._validate import positive_int
from ...errors import InputError
from .envelope import Envelope, differences
from .policy import DCAGPolicy, bundled_model_path
from .setpolicy import SetPolicy, bundled_set_path

#: environment variable naming the cache folder (tests, shared machines)
CACHE_ENV = "AOASWARM_CACHE_DIR"
#: ``module:function`` that trains a policy for an envelope (see :class:`AutoTraining`)
TRAINER = "aoaswarm.learning.auto:train_for_envelope"


def cache_dir(override=None) -> Path:
    """The ``model=auto`` cache folder (see the module docstring)."""
    if override is not None and str(override) != "":
        return Path(override).expanduser()
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "aoaswarm" / "dcag"


@dataclass(frozen=True)
class AutoTraining:
    """Sizes of an on-demand training (part of the cache key).

    Attributes
    ----------
    samples : int
        CRTO-labelled configurations (rows = ``samples * M``).
    epochs : int
        Adam epochs.
    seed : int
    """

    samples: int = 20000
    epochs: int = 30
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "samples", positive_int("auto_samples", self.samples))
        object.__setattr__(self, "epochs", positive_int("auto_epochs", self.epochs))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"`auto_seed` must be an integer >= 0, got {self.seed!r}")


def cache_key(envelope: Envelope, training: AutoTraining) -> str:
    """Hex key of a cached model: the envelope's fields and the training sizes."""
    text = json.dumps(
        {"envelope": envelope.to_dict(), "training": asdict(training)}, sort_keys=True
    )
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def cached_path(envelope: Envelope, training: AutoTraining, folder) -> Path:
    m = "any" if envelope.n_uavs is None else envelope.n_uavs
    return Path(folder) / f"dcag_m{m}_{cache_key(envelope, training)}.onnx"


def _trainer():
    module, _, fn = TRAINER.partition(":")
    try:
        return getattr(import_module(module), fn)
    except ModuleNotFoundError as exc:  # pragma: no cover - the [train] extra is missing
        raise InputError(
            f"model=auto must train a DCAG policy for this envelope, but the training "
            f"package is not available ({exc.name}); install aoaswarm[train]"
        ) from None


def auto_policy(
    envelope: Envelope,
    context,
    *,
    training: AutoTraining | None = None,
    folder=None,
    threads: int = 1,
    progress: bool = True,
    trainer=None,
) -> tuple[DCAGPolicy, str]:
    """The policy for ``envelope`` and where it came from (``"bundled"``, ``"cache"``,
    ``"trained"``). ``trainer`` overrides :data:`TRAINER` (same signature)."""
    training = training or AutoTraining()
    if envelope.n_uavs is None:
        raise InputError("model=auto needs the swarm size of the envelope")
    bundled = bundled_model_path(envelope.n_uavs)
    if bundled is not None:
        policy = DCAGPolicy.load(bundled, threads=threads)
        if not policy.mismatch(envelope):
            return policy, "bundled"
    bundled = bundled_set_path()
    if bundled is not None:
        policy = SetPolicy.load(bundled, threads=threads)
        if not policy.mismatch(envelope):
            return policy, "bundled"
    path = cached_path(envelope, training, cache_dir(folder))
    how = "cache"
    if not path.is_file():
        (trainer or _trainer())(envelope, context, path, training=training, progress=progress)
        how = "trained"
    policy = DCAGPolicy.load(path, threads=threads)
    diff = differences(policy.envelope, envelope) if policy.envelope else ["no envelope"]
    if diff:
        raise InputError(f"cached DCAG model {path} does not hold its key's envelope: {diff}")
    return policy, how
