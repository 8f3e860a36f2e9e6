"""Multi-agent LeRobot datasets <-> TorchRL-style TensorDicts.

Public API (stable names):

* :func:`load` — a dataset folder -> TensorDict with batch ``[frames]``
* :func:`read_info` — agents, tasks and episode lengths of a dataset folder
* :func:`import_official` — official MIMIC-D ``.npy`` files -> a new dataset
* :func:`resolve_official` — a folder, or ``official:<env>`` (imported once, then reused);
  :func:`mimicd.sources.resolve_dataset` also takes ``hf:USER/NAME``
* :func:`official_cache` — where ``official:<env>`` imports go (``$MIMICD_CACHE/official``)
* :func:`to_hdf5` / :func:`from_hdf5` — robomimic-layout HDF5 interop
* :func:`seal` / :func:`verify` — per-file checksums that make a damaged file an error
* :class:`MultiAgentDatasetWriter` — write joint multi-agent episodes (crash-safe)
* :class:`WindowSampler` — episode-aware training windows
* :func:`compute_stats` / :func:`load_stats` — per-agent normalisation statistics
"""

from mimicd.data.hdf5 import from_hdf5, to_hdf5
from mimicd.data.integrity import seal, verify
from mimicd.data.lerobot_io import recover
from mimicd.data.official import import_official, official_cache, resolve_official
from mimicd.data.reader import MultiAgentDatasetInfo, load, read_info
from mimicd.data.schema import AgentSpec, DatasetError, DatasetSpec, Obstacle, Scene
from mimicd.data.stats import compute_stats, load_stats
from mimicd.data.windows import WindowSampler, window_table
from mimicd.data.writer import MultiAgentDatasetWriter

__all__ = [
    "AgentSpec",
    "DatasetError",
    "DatasetSpec",
    "MultiAgentDatasetInfo",
    "MultiAgentDatasetWriter",
    "Obstacle",
    "Scene",
    "WindowSampler",
    "compute_stats",
    "from_hdf5",
    "import_official",
    "load",
    "load_stats",
    "official_cache",
    "read_info",
    "recover",
    "resolve_official",
    "seal",
    "to_hdf5",
    "verify",
    "window_table",
]
