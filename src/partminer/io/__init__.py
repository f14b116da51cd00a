"""partminer.io: read model files into Shapes (one importer for every format) and write them back.

* :func:`read` -- glTF/GLB, FBX (binary and ASCII), OBJ groups, COLLADA, AC3D, OFF, PLY, STL into a
  :class:`~partminer.scene.Shape` in the canonical frame, scene graph and names kept;
* :func:`write_glb` -- a Shape with its scene graph as GLB (deterministic bytes);
* :func:`write_obj` -- a Shape as OBJ with one group per node owning faces.

See ``docs/io.md``.
"""

from .formats import SUPPORTED_EXTENSIONS
from .reader import read
from .writers import write_glb, write_obj

__all__ = ["SUPPORTED_EXTENSIONS", "read", "write_glb", "write_obj"]
