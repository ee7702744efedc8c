"""Precision benchmark: Γ and ∇Γ of single configurations in float32 (what the controller uses)
against float64 (the model's default), for model files, over random configurations.

    .venv/bin/python benchmarks/precision.py                 # every model in models/
    .venv/bin/python benchmarks/precision.py M1.npz M2.npz --samples 10000

Columns: |Γ₃₂ − Γ₆₄| (median, max), the largest |∇Γ₃₂ − ∇Γ₆₄| relative to the largest
component of ∇Γ₆₄, and the float64 single evaluation against the (always float64) batch.
Timings are in ``benchmarks/runtime.py`` (and ``multiarm-sca bench``, which times both).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from multiarm_sca.runtime import load_model, read_model_file
from multiarm_sca.scene import load_scene


def compare(path: Path, samples: int, seed: int) -> dict:
    meta = read_model_file(path).metadata
    scene = load_scene(meta.get("scene", "panda-pair"))
    model = load_model(path, scene)  # float64 by default
    rng = np.random.default_rng(seed)
    Q = rng.uniform(scene.lower, scene.upper, (samples, scene.n_active))
    batch = model.gamma_batch(Q)
    err, gerr, berr = [], [], []
    for q, b in zip(Q, batch, strict=True):
        v32, g32 = model.gamma_and_grad(q, precision="float32")
        v64, g64 = model.gamma_and_grad(q)
        err.append(abs(v32 - v64))
        gerr.append(np.abs(g32 - g64).max() / max(np.abs(g64).max(), 1e-300))
        berr.append(abs(v64 - b))
    return {
        "model": path.name,
        "svs": model.n_support,
        "inputs": model.n_features,
        "f32": model._f32_ok,
        "err_median": float(np.median(err)),
        "err_max": float(np.max(err)),
        "grad_rel_max": float(np.max(gerr)),
        "batch_max": float(np.max(berr)),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="*", type=Path, help="model files (default models/*.npz)")
    parser.add_argument("--samples", type=int, default=3000, help="configurations per model")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    paths = args.models or sorted(Path("models").glob("*.npz"))
    if not paths:
        parser.error("no model files given and none in models/")
    print(f"{args.samples} uniform random configurations per model (seed {args.seed})\n")
    print(
        "| model | SVs | inputs | float32 path | |ΔΓ| median | |ΔΓ| max | ∇Γ rel. max "
        "| float64 vs batch |"
    )
    print("|---|---:|---:|---|---:|---:|---:|---:|")
    for path in paths:
        r = compare(path, args.samples, args.seed)
        print(
            f"| {r['model']} | {r['svs']} | {r['inputs']} | {'yes' if r['f32'] else 'no'} "
            f"| {r['err_median']:.1e} | {r['err_max']:.1e} | {r['grad_rel_max']:.1e} "
            f"| {r['batch_max']:.1e} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
