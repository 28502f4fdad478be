"""Real meshes and random points for the core tests."""

from pathlib import Path

import numpy as np
import trimesh

ASSETS = Path(__file__).resolve().parents[1] / "scenes" / "assets"


def load(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of ``scenes/assets/NAME.obj``, in the file's vertex order."""
    m = trimesh.load(str(ASSETS / f"{name}.obj"), process=False, force="mesh")
    return np.asarray(m.vertices, float), np.asarray(m.faces)


def random_points(V: np.ndarray, count: int, seed: int = 0, spread: float = 0.3) -> np.ndarray:
    """``count`` points scattered around random vertices of ``V``."""
    rng = np.random.default_rng(seed)
    return V[rng.integers(0, len(V), count)] + spread * rng.normal(size=(count, 3))


#: Field parameter sets (n1, n2, k1, k2, b, K): the owl, k1 != k2, small K, b large, K >= N.
PARAMS = [
    (0.5, 1.0, 8, 8, 0.01, 10),
    (1.0, 0.4, 8, 4, 0.01, 10),
    (4, 15, 9, 9, 0.01, 7),
    (0.1, 6, 1, 8, 0.5, 3),
    (1.0, 0.6, 3, 3, 0.2, 500),
]
