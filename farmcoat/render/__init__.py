"""Rendering: a renderer-neutral scene, Mitsuba 3 and POV-Ray behind one protocol, EXR files, previews.

Needs the ``render`` extra (Mitsuba, Dr.Jit, OpenEXR, Pillow).
"""

from .._extras import require

for _module in ("OpenEXR", "PIL"):
    require(_module, "render")
