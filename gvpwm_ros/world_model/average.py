"""A weight average ("model soup") of world models fine-tuned from one checkpoint.

Fine-tunes that start from the same predictor on related data stay in one basin of the loss, and the element-wise
mean of their weights often predicts better than each of them alone (Wortsman et al., 2022, "Model soups"). Unlike an ensemble it costs nothing at planning time: the average is one predictor of the same size.

Only the predictor is averaged. The proprio readout (a linear map from the visual latent to the agent's position,
which the planners do not use) is the first ingredient's: it reads the shared encoder's latent, and the
ingredients' readouts differ only in which training frames each was fitted on. The encoder and decoder
must be the same weights in every ingredient, since they define the latent space the predictors and the planner's
goal and video latents live in; averaging two different encoders would give a latent space none of the predictors
was trained in. The configs (architecture, action and proprio normalisation) must match too.
"""

from __future__ import annotations

from pathlib import Path

import torch

from gvpwm_ros.world_model.model import WorldModel, load_checkpoint


def _same_weights(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _mean_state(states: list[dict[str, torch.Tensor]], weights: list[float]) -> dict[str, torch.Tensor]:
    """sum_i w_i s_i / sum_i w_i per tensor (with unit weights: the plain sum over the count)."""
    total = float(sum(weights))
    return {k: sum(w * s[k] for w, s in zip(weights, states)) / total for k in states[0]}


def average_world_models(paths: list[str | Path], weights: list[float] | None = None) -> tuple[WorldModel, dict]:
    """(model, meta): the predictors of the checkpoints at `paths` averaged with `weights` (normalised to sum 1;
    None: uniform), on the first checkpoint's encoder, decoder and proprio readout; every one must share the encoder
    and decoder.

    ValueError when fewer than two paths are given, the weights do not fit, or the ingredients differ in config,
    encoder or decoder. meta records the ingredients and their weights."""
    if len(paths) < 2:
        raise ValueError(f"a weight average needs at least two checkpoints, got {len(paths)}")
    if weights is None:
        weights = [1.0] * len(paths)
    if len(weights) != len(paths) or not all(isinstance(w, (int, float)) and w > 0 for w in weights):
        raise ValueError(f"weights must be {len(paths)} positive numbers, one per checkpoint, got {weights!r}")
    weights = [float(w) for w in weights]

    models = [load_checkpoint(p)[0] for p in paths]
    first = models[0]
    for path, model in zip(paths[1:], models[1:]):
        if model.cfg.to_dict() != first.cfg.to_dict():
            diff = sorted(k for k, v in model.cfg.to_dict().items() if first.cfg.to_dict().get(k) != v)
            raise ValueError(f"{path}: its config differs from {paths[0]}'s in {diff}; only fine-tunes of one "
                             "model can be averaged")
        for part in ("encoder", "decoder"):
            if not _same_weights(getattr(model, part).state_dict(), getattr(first, part).state_dict()):
                raise ValueError(f"{path}: its {part} differs from {paths[0]}'s; averaged predictors must share "
                                 "one frozen encoder and decoder (train them with --encoder-from the same model)")

    first.predictor.load_state_dict(_mean_state([m.predictor.state_dict() for m in models], weights))
    meta = {"average": {"checkpoints": [str(p) for p in paths], "weights": [w / sum(weights) for w in weights]}}
    return first, meta
