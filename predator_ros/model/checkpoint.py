"""One-file checkpoints: weights, the full config (with its frozen neighbour limits) and extras.

The file is a plain torch.save of tensors, strings, numbers, lists and dicts, so it loads with
torch.load(weights_only=True) (no pickled code runs). A SHA-256 digest over config and weights
turns silent corruption into a CheckpointError instead of a model with damaged weights.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import re
import warnings
from pathlib import Path

import torch

from predator_ros.model.config import ModelConfig
from predator_ros.model.predator import PredatorModel

FORMAT = "predator_ros.model/1"
_PLAIN = (str, int, float, bool, type(None), torch.Tensor)


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupted or does not fit this model code; the text (one line) names the
    file and the reason, and never advises unsafe loading."""


def _digest(config: dict, state: dict) -> str:
    sha = hashlib.sha256(json.dumps(config, sort_keys=True).encode())
    for name in sorted(state):
        tensor = state[name].detach().cpu().contiguous()
        sha.update(f"{name}:{tensor.dtype}:{tuple(tensor.shape)}".encode())
        sha.update(tensor.view(-1).view(torch.uint8).numpy().tobytes())
    return sha.hexdigest()


def _check_plain(value, where: str = "extra") -> None:
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise CheckpointError(f"{where}: keys must be strings, got {key!r}")
            _check_plain(item, f"{where}.{key}")
    elif isinstance(value, (list, tuple)):
        for index, item in enumerate(value):
            _check_plain(item, f"{where}[{index}]")
    elif not isinstance(value, _PLAIN):
        raise CheckpointError(f"{where}: {type(value).__name__} cannot be loaded with weights_only=True")


def _one_line(error: Exception, limit: int = 300) -> str:
    """An error's text on one line, at most `limit` characters, or its type when it has none."""
    text = " ".join(str(error).split()) or type(error).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _first_sentence(error: Exception) -> str:
    """The first sentence of an error's text (torch appends paragraphs of advice)."""
    return re.split(r"(?<=\.) ", _one_line(error), maxsplit=1)[0]


def _unpickler_reason(error: Exception) -> str:
    """What torch's weights-only unpickler refused, without its advice to load with weights_only=False
    (that would run whatever code the file holds)."""
    found = re.search(r"WeightsUnpickler error:\s*(.+?)(?:\n\n|$)", str(error), re.DOTALL)
    return " ".join(found.group(1).split()) if found else type(error).__name__


def save_checkpoint(path: str | Path, model: PredatorModel, extra: dict | None = None) -> None:
    """Write model weights + config + extra (plain values only: numbers, strings, tensors, ...)."""
    extra = {} if extra is None else extra
    _check_plain(extra)
    config = model.cfg.to_dict()
    state = {name: tensor.detach().cpu() for name, tensor in model.state_dict().items()}
    path = Path(path)
    temporary = path.with_name(path.name + ".partial")
    torch.save(
        {"format": FORMAT, "config": config, "state_dict": state, "extra": extra, "digest": _digest(config, state)},
        temporary,
    )
    temporary.replace(path)  # never leave a half-written file under the real name


def load_checkpoint(path: str | Path, map_location="cpu") -> tuple[PredatorModel, dict]:
    """(model on map_location, extra). Raises CheckpointError for anything unusable."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint file at {path}")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path} is empty (0 bytes)")
    try:
        with warnings.catch_warnings():  # torch warns about pickle protocols before the error it raises
            warnings.simplefilter("ignore")
            data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        raise CheckpointError(
            f"{path} is not a {FORMAT} checkpoint: it holds pickled objects other than tensors "
            f"and plain values ({_unpickler_reason(error)}); they were refused, none of it ran"
        ) from None
    except Exception as error:  # torch raises many types for damaged archives
        raise CheckpointError(f"{path} is corrupted or not a torch file: {_first_sentence(error)}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a {FORMAT} checkpoint")
    try:
        config, state = data["config"], data["state_dict"]
        if _digest(config, state) != data["digest"]:
            raise CheckpointError(f"{path} is corrupted: its digest does not match its content")
        model = PredatorModel(ModelConfig.from_dict(config))
        model.load_state_dict(state, strict=True)
    except CheckpointError:
        raise
    except (KeyError, TypeError, ValueError, RuntimeError) as error:
        raise CheckpointError(f"{path} does not fit this model: {_one_line(error)}") from None
    return model.to(map_location), data["extra"]
