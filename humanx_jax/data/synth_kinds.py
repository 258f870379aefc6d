"""The catalogue of the built-in set's first 15 kinds (:mod:`humanx_jax.data.synth`, version
1): their order, which of them are face to face or bring hands together, and the function that
makes each (from :mod:`~humanx_jax.data.synth_kinds_touch` and
:mod:`~humanx_jax.data.synth_kinds_apart`). Every kind function takes a scene
(:class:`~humanx_jax.data.synth_body._Scene`) and returns (actor body, reactor body, texts,
info); info["contact"] is a (T,) bool of the interaction frames. The locomotion kinds of
version 2 are in :mod:`~humanx_jax.data.synth_locomotion`.
"""

from __future__ import annotations

from humanx_jax.data import synth_kinds_apart, synth_kinds_touch

KINDS: tuple[str, ...] = (
    "handshake", "high_five", "wave_back", "hug", "push", "pull_by_hand", "bow",
    "walk_together", "dance_mirror", "dodge_punch", "pass_object", "sit_beside",
    "follow", "back_away", "point_and_look",
)
# Kinds in which the two people face each other during the interaction.
FACE_TO_FACE = frozenset({"handshake", "high_five", "wave_back", "hug", "push", "pull_by_hand",
                          "bow", "dance_mirror", "dodge_punch", "pass_object", "back_away"})
# Kinds in which one wrist of each person meets the other's (< 8 cm) at the contact frames.
HAND_CONTACT = frozenset({"handshake", "high_five", "pass_object", "pull_by_hand"})

_BOTH = {**synth_kinds_touch.KIND_FN, **synth_kinds_apart.KIND_FN}
assert sorted([*synth_kinds_touch.KIND_FN, *synth_kinds_apart.KIND_FN]) == sorted(KINDS)
# {kind: kind function}, in the order of KINDS.
KIND_FN = {k: _BOTH[k] for k in KINDS}
