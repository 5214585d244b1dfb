"""How hard each term of the training loss pulls: the gradient norm of each term, over all weights and
over the trunk (everything but the heads), on a few training batches of a checkpoint.

    .venv/bin/python scripts/loss_gradients.py --ckpt checkpoints/multitask18.pt --preset mt18 --batches 2 \
        data/demos/close_jar data/demos/meat_off_grill data/demos/open_drawer

Batches are drawn as training draws them (the preset's episodes per step and window; episodes uniform
over the datasets, ``--seed``), the model in training mode. The terms are weighted as in the preset, but
``pos`` is the position MSE at weight 1 (its ``position_loss`` is printed beside it), so the line says
which weight would balance it. One forward pass per term (the fused layers backpropagate a graph once),
each with the same dropout masks.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

HEADS = ("position.", "rotation.")


def term_gradients(model, batch, cfg, seed: int = 0) -> dict[str, dict[str, float]]:
    """{term: {loss, grad, trunk}} for each term of ``loss_terms`` (``pos`` at weight 1); every term's
    forward pass draws the same dropout masks (torch's generator set to ``seed`` for each)."""
    import torch

    from polarnet_ms.training.loop import forward
    from polarnet_ms.training.loss import loss_terms

    named = list(model.named_parameters())

    def norm(grads, names) -> float:
        return float(torch.sqrt(sum((g.float() ** 2).sum() for (n, _), g in zip(named, grads)
                                    if g is not None and n in names)))

    everything = {n for n, _ in named}
    trunk = {n for n in everything if not n.startswith(HEADS)}
    out = {}
    while True:
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            output = {k: v.float() for k, v in forward(model, batch, torch.device("cpu")).items()}
        terms = loss_terms(output, batch["target"], cfg.heatmap_loss, cfg.heatmap_sigma, 1.0)
        name = list(terms)[len(out)]
        grads = torch.autograd.grad(terms[name], [p for _, p in named], allow_unused=True)
        out[name] = dict(loss=terms[name].item(), grad=norm(grads, everything), trunk=norm(grads, trunk))
        if len(out) == len(terms):
            return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ckpt", required=True, help="PolarNet checkpoint (a run's or an exported one)")
    p.add_argument("--preset", default="mt18", help="the training preset whose loss weights and batches to use")
    p.add_argument("--batches", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("datasets", nargs="+", help="demo_gen datasets or point-cloud caches")
    args = p.parse_args(argv)

    from polarnet_ms.checkpoint import CheckpointError, load_checkpoint
    from polarnet_ms.model.polarnet import PolarNet, PolarNetConfig
    from polarnet_ms.training.config import PRESETS, TrainConfig, TrainError
    from polarnet_ms.training.data import Collate, WindowDataset, episodes_of, load_data

    if args.preset not in PRESETS:
        print(f"error: unknown preset {args.preset}; one of {', '.join(PRESETS)}", file=sys.stderr)
        return 2
    cfg = TrainConfig(datasets=args.datasets, **{k: v for k, v in PRESETS[args.preset].items()
                                                 if k in TrainConfig.__dataclass_fields__})
    try:
        ck = load_checkpoint(args.ckpt)
        caches, _, text = load_data(cfg, build=True)
    except (CheckpointError, TrainError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    model = PolarNet(PolarNetConfig.from_dict(ck["model_config"]))
    model.load_state_dict({k: v.float() for k, v in ck["model"].items()})
    model.train()
    windows = WindowDataset(episodes_of(caches), text, cfg.npoints, cfg.max_window)
    collate = Collate(model.cfg)
    rng = np.random.default_rng(args.seed)
    print(f"{args.ckpt} (step {ck['step']}), preset {args.preset}: position_loss {cfg.position_loss}, "
          f"heatmap_loss {cfg.heatmap_loss}")
    for b in range(args.batches):
        chosen = rng.choice(len(windows), cfg.batch_episodes, replace=False)
        batch = collate([windows[(int(i), int(rng.integers(2 ** 31)))] for i in chosen])
        grads = term_gradients(model, batch, cfg, args.seed + b)
        print(f"batch {b} ({len(batch['target'])} keysteps): " + " | ".join(
            f"{k} loss {g['loss']:.3g}, gradient {g['grad']:.3g} (trunk {g['trunk']:.3g})" for k, g in grads.items()))
        ratio = max(g["trunk"] for k, g in grads.items() if k != "pos") / grads["pos"]["trunk"]
        print(f"  the largest other term's trunk gradient is {ratio:.0f}x the position MSE's at weight 1")
    return 0


if __name__ == "__main__":
    sys.exit(main())
