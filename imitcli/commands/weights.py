"""`imitcli weights convert FILE.h5`: Keras' MobileNet v1 weights as a file ``backbone.weights=`` takes."""

from __future__ import annotations

from pathlib import Path

from imitcli.errors import UserError


def convert(src: Path, out: Path | None = None) -> str:
    """Convert a Keras MobileNet ``.h5`` (legacy Keras 2 layout) into a torch file; return the line to print.

    Args:
        src: the Keras file, e.g. ``mobilenet_1_0_224_tf_no_top.h5`` as ``keras.applications`` downloads it.
        out: where to write (default: beside ``src``, with ``.pt``).

    Raises:
        UserError: a missing or damaged source, a foreign layout, or an output that is not a ``.pt``.
    """
    from imitcli.perception.weights import convert_keras_file

    target = out if out is not None else src.with_suffix(".pt")
    if target.suffix != ".pt":
        raise UserError(f"weights convert: --out {target} must end in .pt")
    if target.resolve() == src.resolve():
        raise UserError(f"weights convert: --out {target} is the source file; pass another path")
    convert_keras_file(src, target)
    return (
        f"wrote {target}: Keras MobileNet v1 weights, inputs scaled to [-1, 1] "
        f"(backbone.mean=[0.5,0.5,0.5] backbone.std=[0.5,0.5,0.5]); use backbone=mobilenet backbone.weights={target}"
    )
