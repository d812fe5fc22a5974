"""Named recipes. Each value that differs from SPEC.md's Table 2.2 says why (see README's
"Tuning log" for what each change did)."""
from __future__ import annotations

PRESETS: dict[str, dict[str, object]] = {
    # The flagship: the 1x14 augmented actor (both groups) to >= 95% pole-stable success.
    "train-min": dict(
        augmentation_group="both",
        actor_hidden=(14,),
    ),
}
