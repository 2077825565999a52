"""Reading the torch checkpoints of the map-quality models (the VAE and the defect detector).

A checkpoint is one ``torch.save`` dict with a ``format`` name, a ``version``, the
model's ``config`` (a :func:`worlds.config.stage` dataclass as a plain dict) and its
``state_dict``. Every way such a file can be wrong (missing, unreadable, another format
or version, a configuration or weights that do not fit) is one :class:`InputError` naming
the file and the field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import torch
from torch import nn

from worlds.errors import InputError

C = TypeVar("C")
N = TypeVar("N", bound=nn.Module)

# Configuration fields that older checkpoints carry and the models no longer have; reading
# ignores them. ``threads``: torch now always runs on one CPU thread
# (:func:`quality.maps.vae_net.torch_session`), as the default had it.
RETIRED_FIELDS = frozenset({"threads"})


def read_checkpoint(path: Path, fmt: str, version: int, what: str, label: str) -> dict[str, Any]:
    """The checkpoint dict in ``path``, checked for its format and version.

    Args:
        path: The file.
        fmt: The expected ``format`` entry.
        version: The expected ``version`` entry.
        what: What the file holds, for the messages ("model", "detector").
        label: The kind of checkpoint, for the messages ("map-quality model").
    """
    if not path.is_file():
        raise InputError(f"no such {what} file (not found)", source=path, hint="train one")
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        raise InputError(
            f"cannot read the {what} file ({type(exc).__name__}): not a {label} checkpoint",
            source=path,
            hint=f"the file is damaged or not a {label}; train a new one",
        ) from None
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise InputError(f"not a {label} checkpoint", source=path, field="format")
    if doc.get("version") != version:
        raise InputError(
            f"checkpoint version {doc.get('version')!r} is not {version}",
            source=path,
            field="version",
            hint=f"retrain the {what}",
        )
    return doc


def checkpoint_config(cls: type[C], doc: dict[str, Any], path: Path) -> C:
    """The checkpoint's ``config`` entry as a ``cls`` stage (:data:`RETIRED_FIELDS` dropped)."""
    try:
        return cls(**{k: v for k, v in doc["config"].items() if k not in RETIRED_FIELDS})
    except (TypeError, KeyError, AttributeError) as exc:
        raise InputError(f"bad configuration: {exc}", source=path, field="config") from None
    except InputError as exc:
        raise exc.within(path) from None


def load_weights(network: N, doc: dict[str, Any], path: Path, what: str, device: str) -> N:
    """``network`` with the checkpoint's weights, on ``device``, in evaluation mode."""
    try:
        network.load_state_dict(doc["state_dict"])
    except (RuntimeError, KeyError) as exc:
        raise InputError(
            f"weights do not match the configuration: {str(exc).splitlines()[0]}",
            source=path,
            field="state_dict",
            hint=f"the file is damaged; train a new {what}",
        ) from None
    return network.to(torch.device(device)).eval()
