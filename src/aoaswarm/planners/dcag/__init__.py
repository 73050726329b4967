"""DCAG at run time: what *flies* a trained policy (no torch, no :mod:`aoaswarm.learning`).

- :mod:`.planner`: :class:`DCAGPlanner`, the distributed planner of the simulator;
- :mod:`.policy`: :class:`DCAGPolicy`, an exported ONNX policy run with onnxruntime, and the
  bundled models;
- :mod:`.features`: local views -> network features, network outputs -> headings;
- :mod:`.filter`: the per-agent safety filter;
- :mod:`._kernels`: the compiled (numba) features / decoding / filter step;
- :mod:`.spec`: :class:`PolicySpec` (shape, meaning and envelope of a policy) and the model
  metadata.

Training, datasets and export sit above in :mod:`aoaswarm.learning`, which imports this
package; this package never imports :mod:`aoaswarm.learning`.
"""

from .filter import safety_filter, safety_params
from .planner import DCAGPlanner, local_view
from .policy import DCAGPolicy, bundled_model_path, bundled_policy, bundled_sizes
from .spec import PolicySpec

__all__ = [
    "DCAGPlanner",
    "DCAGPolicy",
    "PolicySpec",
    "bundled_model_path",
    "bundled_policy",
    "bundled_sizes",
    "local_view",
    "safety_filter",
    "safety_params",
]
