"""The renderers behind one protocol, a registry by name, and the one place frames become EXRs.

A renderer takes a renderer-neutral :class:`~farmcoat.render.scene.Scene` and returns layers
(``{"rgba": (H,W,4) float32, ...AOVs}``); :func:`render_to_exr` writes them with the renderer's
header attributes. Adding a renderer is a class with the methods of :class:`Renderer` and a line in
:data:`RENDERERS`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np

from farmcoat.errors import FarmcoatError
from farmcoat.render.exr import write_exr


class Renderer(Protocol):
    """What every renderer provides."""

    name: str

    def check_available(self) -> None:
        """Raise a one-line FarmcoatError when this renderer cannot run on this machine."""

    def render(self, scene: Any, threads: int | None = None) -> dict[str, np.ndarray]:
        """The layers of ``scene``: ``rgba`` and the AOVs it can give."""

    def record(self) -> dict[str, str]:
        """What the manifest and the EXR header record of the renderer (name, variant)."""


class Mitsuba:
    """Mitsuba 3 with the variant chosen once per process (see :mod:`farmcoat.render.variant`)."""

    name = "mitsuba"

    def __init__(self, variant: str = "auto") -> None:
        self.variant = variant

    def check_available(self) -> None:
        from farmcoat._extras import require

        require("mitsuba", "render")

    def render(self, scene: Any, threads: int | None = None) -> dict[str, np.ndarray]:
        from farmcoat.render import mitsuba

        return mitsuba.render(scene, variant=self.variant, threads=threads)

    def record(self) -> dict[str, str]:
        from farmcoat.render.variant import set_variant

        return {"renderer": self.name, "variant": set_variant(self.variant)}


class PovRay:
    """POV-Ray 3.7, run headless as a subprocess (RGBA and the AOVs of :data:`farmcoat.render.povray.AOVS`)."""

    name = "povray"

    def __init__(self, executable: str | None = None, timeout: float = 600) -> None:
        self.executable, self.timeout = executable, timeout

    def check_available(self) -> None:
        from farmcoat.render.povray import find_povray

        find_povray(self.executable)

    def render(self, scene: Any, threads: int | None = None) -> dict[str, np.ndarray]:
        from farmcoat.render import povray

        return povray.render(scene, povray=self.executable, timeout=self.timeout, threads=threads)

    def record(self) -> dict[str, str]:
        return {"renderer": self.name, "variant": self.name}


#: renderer name -> its class
RENDERERS: dict[str, type] = {"mitsuba": Mitsuba, "povray": PovRay}


def renderer_for(name: str, **options: Any) -> Renderer:
    """The renderer called ``name``, built with ``options`` (e.g. ``variant`` for Mitsuba)."""
    try:
        cls = RENDERERS[name]
    except KeyError:
        raise FarmcoatError(f"renderer: unknown renderer {name!r} (known: {', '.join(RENDERERS)})") from None
    return cls(**options)


def renderer_of(render_spec: Any) -> Renderer:
    """The renderer a job's ``render:`` section asks for."""
    options = {"variant": render_spec.variant} if render_spec.renderer == "mitsuba" else {}
    return renderer_for(render_spec.renderer, **options)


def render_to_exr(
    renderer: Renderer,
    scene: Any,
    path: str | Path,
    threads: int | None = None,
    metadata: dict[str, str] | None = None,
    **settings: Any,
) -> dict[str, np.ndarray]:
    """Render ``scene`` and write its layers to the EXR ``path`` (atomically), with the renderer,
    variant, spp and seed in the header beside ``metadata``; returns the layers. ``settings``: the
    file's, as :func:`farmcoat.render.exr.write_exr` takes them (``half``, ``names``, ``parts``,
    ``compression``, ``colorspace``, ``fps``, ``frame``)."""
    layers = renderer.render(scene, threads=threads)
    header = {**renderer.record(), "spp": str(scene.spp), "seed": str(scene.seed), **(metadata or {})}
    extra: dict[str, np.ndarray] = {}
    samples = layers.pop("cryptomatte", None)
    if samples is not None:
        extra, crypto_header = _cryptomattes(scene, samples)
        header.update(crypto_header)
    write_exr(path, layers, metadata=header, extra=extra, **settings)
    return layers


def _cryptomattes(scene: Any, samples: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The CryptoFeather and CryptoCoat layers of a frame from its per-sample feather ids."""
    from farmcoat.render import cryptomatte

    feathers, meta = cryptomatte.encode(samples, scene.feather_names, "CryptoFeather")
    coats = sorted(set(scene.feather_coats))
    owner = np.array([coats.index(c) for c in scene.feather_coats] + [-1], dtype=np.int64)
    by_coat, coat_meta = cryptomatte.encode(owner[samples], coats, "CryptoCoat")  # index -1 picks the -1 padding
    return {**feathers, **by_coat}, {**meta, **coat_meta}
