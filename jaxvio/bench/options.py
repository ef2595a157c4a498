"""Option types that ``jaxvio demo`` / ``jaxvio run`` and the benchmarks share (this module
imports nothing heavy, so ``jaxvio --help`` stays fast)."""

from __future__ import annotations

import argparse

__all__ = ["chi2_threshold", "CHI2_HELP"]

#: ``--chi2``'s help text.
CHI2_HELP = ("threshold of the per-observation chi-square outlier gate (WindowConfig.outlier_chi2; default 5.99, "
             "chi2(2)'s 95 %% quantile); 'off': VINS-Mono's whole-landmark gate instead")


def chi2_threshold(text: str) -> float | None:
    """``--chi2 Q``: a positive threshold; ``--chi2 off``: ``None`` (VINS-Mono's gate)."""
    if text.lower() == "off":
        return None
    try:
        q = float(text)
    except ValueError:
        q = float("nan")
    if not q > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number or 'off', got {text!r}")
    return q
