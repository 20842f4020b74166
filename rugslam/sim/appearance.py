"""What each actor looks like to the camera: a colour per part, drawn per actor from the seed.

Pedestrians wear clothes (torso and arms, legs) from palettes that include the forest's own
greens, browns and greys, so that a detector cannot find them by colour alone; their heads are
skin tones or, now and then, a hat or hood. Trolleys get a frame, a basket and a handle colour.
Every colour is jittered a little per actor. Only the camera uses this: the actors' shapes,
hence the lidar and the ground truth, do not change.
"""

from __future__ import annotations

import numpy as np

from rugslam.sim.actors import PARTS, Actor
from rugslam.types import SemanticClass

#: Albedo palettes (RGB, 0..1), per class and part in the order of :data:`PARTS`.
_FOREST = [(0.16, 0.30, 0.14), (0.28, 0.34, 0.16), (0.36, 0.40, 0.22)]  # forest / olive greens
_BROWNS = [(0.36, 0.24, 0.14), (0.48, 0.36, 0.22), (0.60, 0.50, 0.34)]  # brown, tan, khaki
_GREYS = [(0.12, 0.12, 0.13), (0.34, 0.34, 0.36), (0.60, 0.60, 0.60)]  # black, grey, light grey
_BLUES = [(0.10, 0.14, 0.30), (0.18, 0.26, 0.46), (0.30, 0.40, 0.58)]  # navy, denim, light blue
# red, orange, cream, plum
_BRIGHT = [(0.80, 0.18, 0.12), (0.92, 0.46, 0.08), (0.85, 0.82, 0.74), (0.50, 0.16, 0.30)]
_SKIN = [(0.94, 0.76, 0.62), (0.84, 0.62, 0.46), (0.66, 0.46, 0.32), (0.46, 0.30, 0.20), (0.30, 0.20, 0.14)]

PALETTES: dict[SemanticClass, list[list[tuple[float, float, float]]]] = {
    SemanticClass.PERSON: [
        _BLUES + _GREYS + _BROWNS + _FOREST,  # legs
        _FOREST + _BROWNS + _GREYS + _BLUES + _BRIGHT,  # torso and arms
        _SKIN,  # head (a hat or hood now and then, below)
    ],
    SemanticClass.TROLLEY: [
        _GREYS + [(0.20, 0.20, 0.22)],  # wheels and frame
        [(0.95, 0.72, 0.08), (0.18, 0.36, 0.70), (0.20, 0.45, 0.22), (0.75, 0.16, 0.12), (0.62, 0.62, 0.64)]
        + _BROWNS + _FOREST[:2],  # basket
        _GREYS + [(0.75, 0.16, 0.12), (0.18, 0.36, 0.70)],  # handle
    ],
}
#: Chance that a pedestrian's head is a hat or hood of a clothing colour rather than skin.
HAT_PROBABILITY = 0.25
#: Per-channel multiplicative jitter of each colour, +- this fraction.
JITTER = 0.12


def actor_colours(actors: list[Actor], rng: np.random.Generator) -> np.ndarray:
    """(M, P, 3) float32 albedo of each part of each actor (P: the most parts of any class).

    Draws a fixed number of values per actor whatever its class, so that one actor's colours do
    not depend on the classes of the actors before it beyond its own draw.
    """
    n_parts = max(len(p) for p in PARTS.values())
    out = np.zeros((len(actors), n_parts, 3), np.float32)
    for m, actor in enumerate(actors):
        picks = rng.random(n_parts + 1)  # a palette pick per part, and whether a hat
        jitter = 1.0 + JITTER * (2.0 * rng.random((n_parts, 3)) - 1.0)
        palettes = PALETTES[actor.semantic]
        for p, palette in enumerate(palettes):
            if actor.semantic == SemanticClass.PERSON and p == 2 and picks[-1] < HAT_PROBABILITY:
                palette = PALETTES[SemanticClass.PERSON][1]
            colour = np.array(palette[int(picks[p] * len(palette))]) * jitter[p]
            out[m, p] = np.clip(colour, 0.0, 1.0)
    return out
