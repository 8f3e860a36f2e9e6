"""Checks on data handed to mimicd, with errors that say where the problem is.

Every check raises :class:`~mimicd.data.schema.DatasetError` naming the feature, the episode and
(when known) the frame, so a user can find the bad sample in their own collection code.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from mimicd.data.schema import DatasetError, DatasetSpec


def where(episode: int | None, frame: int | None = None, source: str | None = None) -> str:
    parts = []
    if source:
        parts.append(str(source))
    if episode is not None:
        parts.append(f"episode {episode}")
    if frame is not None:
        parts.append(f"frame {frame}")
    return ", ".join(parts) if parts else "input"


def check_array(value, *, feature: str, dim: int, at: str, frames: int | None = None) -> np.ndarray:
    """Return ``value`` as a float32 array of shape ``(dim,)`` (or ``(frames, dim)``).

    Rejects float64 (silent down-casting hides precision bugs in collection code), wrong shapes,
    and NaN/inf values.
    """
    if hasattr(value, "detach"):  # torch.Tensor
        value = value.detach().cpu().numpy()
    arr = np.asarray(value)
    if arr.dtype == np.float64:
        raise DatasetError(
            f"{at}: '{feature}' is float64, but mimicd datasets store float32; "
            "convert it explicitly (e.g. x.astype(np.float32)) so the rounding is your choice"
        )
    if arr.dtype != np.float32:
        raise DatasetError(f"{at}: '{feature}' has dtype {arr.dtype}, expected float32")
    expected = (dim,) if frames is None else (frames, dim)
    if arr.shape != expected:
        raise DatasetError(
            f"{at}: '{feature}' has shape {arr.shape}, expected {expected} "
            f"(dims must not change between frames or episodes)"
        )
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr.reshape(-1, dim)))[0]
        frame_hint = f" at frame {bad[0]}" if frames is not None else ""
        raise DatasetError(f"{at}: '{feature}' holds NaN or inf{frame_hint} (dim {bad[-1]})")
    return arr


def check_per_agent(
    values: Mapping | None, *, kind: str, spec: DatasetSpec, at: str, required: bool
) -> Mapping:
    """Check that a per-agent mapping holds exactly the spec's agents."""
    if values is None:
        if required:
            raise DatasetError(f"{at}: '{kind}' is missing (a mapping agent name -> array)")
        return {}
    if not isinstance(values, Mapping):
        raise DatasetError(
            f"{at}: '{kind}' must be a mapping agent name -> array, got {type(values).__name__}"
        )
    missing = [a for a in spec.agent_names if a not in values]
    if missing:
        raise DatasetError(f"{at}: '{kind}' lacks agent(s) {missing}; every frame needs all agents")
    extra = [a for a in values if a not in spec.agent_names]
    if extra:
        raise DatasetError(
            f"{at}: '{kind}' has unknown agent(s) {extra}; the dataset's agents are "
            f"{spec.agent_names}"
        )
    return values


def check_images(
    values: Mapping | None, *, cameras, at: str, frames: int | None = None
) -> dict[str, np.ndarray]:
    """Camera name -> uint8 frames ``(H, W, 3)`` (or ``(frames, H, W, 3)``), exactly the spec's
    cameras."""
    names = [c.name for c in cameras]
    given = dict(values or {})
    if set(given) != set(names):
        raise DatasetError(
            f"{at}: images given for cameras {sorted(given)}, but the dataset spec has "
            f"{sorted(names)}"
        )
    out = {}
    for cam in cameras:
        arr = given[cam.name]
        if hasattr(arr, "detach"):
            arr = arr.detach().cpu().numpy()
        arr = np.asarray(arr)
        expected = (cam.height, cam.width, 3)
        expected = expected if frames is None else (frames, *expected)
        if arr.dtype != np.uint8 or arr.shape != expected:
            raise DatasetError(
                f"{at}: camera '{cam.name}' frames are {arr.dtype} {arr.shape}, expected uint8 "
                f"{expected} (RGB)"
            )
        out[cam.feature] = arr
    return out
