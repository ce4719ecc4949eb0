"""mpn: the Multimodal Policy Network's binning world for the Python robot-learning ecosystem.

A thin layer over the Rust crates (``mpn._mpn``, built by maturin from ``crates/mpn-py``):

* :class:`BinningEnv` — a ``gymnasium.Env`` on exactly the evaluation's scenes;
* :func:`evaluate` — any Python policy on the scenes, seeds, statistics and JSON schema of
  ``cargo xtask eval``;
* :class:`MpnPolicy` — a trained checkpoint as a policy; :class:`ScriptedPolicy` — the
  scripted demonstrator;
* :class:`Dmp` — the batched DMP on numpy arrays (``mpn.torch.DmpRollout`` for autograd);
* :func:`load_dataset`, :func:`generate_dataset`, :func:`export_lerobot` — datasets.

Errors are ordinary Python exceptions (``ValueError``, ``FileNotFoundError``,
``RuntimeError`` …) carrying the Rust crates' messages.
"""

from ._mpn import (
    CONDITIONS,
    EVAL_VERSION,
    Dmp,
    MpnPolicy,
    ScriptedPolicy,
    evaluate,
    generate_dataset,
    load_dataset,
)
from .env import BinningEnv
from .lerobot import LEROBOT_CODEBASE_VERSION, export_lerobot

__all__ = [
    "BinningEnv",
    "CONDITIONS",
    "Dmp",
    "EVAL_VERSION",
    "LEROBOT_CODEBASE_VERSION",
    "MpnPolicy",
    "ScriptedPolicy",
    "evaluate",
    "export_lerobot",
    "generate_dataset",
    "load_dataset",
]

__version__ = "0.1.0"

gymnasium_id = "mpn/Binning-v0"
try:
    import gymnasium as _gym

    if gymnasium_id not in _gym.registry:
        _gym.register(id=gymnasium_id, entry_point="mpn.env:BinningEnv")
except ImportError:  # pragma: no cover - gymnasium is a dependency
    pass
