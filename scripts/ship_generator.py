#!/usr/bin/env python3
"""Ship a trained video generator: RUN/model.pt -> gvpwm_ros/checkpoints/<env>_videogen.pt, RUN/manifest.json beside it.

    .venv/bin/python scripts/ship_generator.py --run runs/pusht_videogen [--half]

The manifest keeps the run's commands, data, steps and time as `gvpwm video train` wrote them; only its checkpoint
field names the shipped file (and, with --half, its float16 file's size and sha256; the run's own float32 file is
then `trained_sha256`). A run that did not finish, or whose model.pt is not the manifest's, is refused.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MAX_BYTES = 20 * 1024 * 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a gvpwm video train run folder")
    parser.add_argument("--half", action="store_true", help="store the weights in float16 (half the file; loaded "
                        "as float32)")
    args = parser.parse_args()
    manifest = json.loads((args.run / "manifest.json").read_text())
    model = args.run / manifest["checkpoint"]
    if not manifest["training"].get("finished"):
        raise SystemExit(f"{args.run}: training did not finish ({manifest['training']['steps']} steps)")
    if hashlib.sha256(model.read_bytes()).hexdigest() != manifest["sha256"]:
        raise SystemExit(f"{model} is not the model its manifest describes (sha256 differs)")
    if model.stat().st_size > MAX_BYTES:
        raise SystemExit(f"{model} is {model.stat().st_size} bytes, over the {MAX_BYTES} limit")
    name = f"{manifest['config']['env']}_videogen"
    target = ROOT / "gvpwm_ros" / "checkpoints"
    out = target / f"{name}.pt"
    if args.half:
        from gvpwm_ros.video.generator.checkpoint import generator_train_info, load_generator, save_generator

        save_generator(load_generator(model), out, train=generator_train_info(model), half=True)
        manifest["trained_sha256"] = manifest["sha256"]
        manifest["sha256"] = hashlib.sha256(out.read_bytes()).hexdigest()
        manifest["size_bytes"] = out.stat().st_size
        manifest["storage"] = "float16"
    else:
        shutil.copyfile(model, out)
    manifest["checkpoint"] = f"{name}.pt"
    (target / f"{name}.json").write_text(json.dumps(manifest, indent=1) + "\n")
    print(f"shipped {target / name}.pt and .json")


if __name__ == "__main__":
    main()
