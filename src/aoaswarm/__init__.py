"""aoaswarm: passive AOA localization of an RF emitter by a UAV swarm, and heading planning.

Stable interface (DESIGN section 10)::

    import aoaswarm as aw
    noise = aw.RangeDependentNoise(a=0.01, snr0=10.0, r0=1000.0)
    aw.fisher.fim(sensors, emitter, noise, samples=1, variance_term=True)
    aw.fisher.trace_crlb(sensors, emitter, noise)
    aw.geometry.optimal_angles(ranges, noise)
    aw.estimators.ml(sensors, bearings, noise=noise)
"""

from importlib import import_module

from .core import angles, fisher, noise
from .core.noise import ConstantNoise, NoiseModel, RangeDependentNoise
from .errors import InputError

__version__ = "0.1.0"

_LAZY = {"geometry": "aoaswarm.core.geometry", "estimators": "aoaswarm.estimators"}


def __getattr__(name):
    # geometry and estimators load on first use so the CLI starts fast
    if name in _LAZY:
        mod = import_module(_LAZY[name])
        globals()[name] = mod
        return mod
    raise AttributeError(f"module 'aoaswarm' has no attribute {name!r}")


__all__ = [
    "ConstantNoise",
    "InputError",
    "NoiseModel",
    "RangeDependentNoise",
    "__version__",
    "angles",
    "estimators",
    "fisher",
    "geometry",
    "noise",
]
