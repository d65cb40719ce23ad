"""Ray-casting backends, by the name ``LidarConfig.backend`` gives them.

``bullet`` is PyBullet's ``rayTestBatch`` (the reference); ``embree`` mirrors the scene into
Embree 4 and is 15 to 70 times faster (bench/bench_lidar.py), calling Embree's C API from numba
(``SCENE_APIS``: ``direct``, or ``embreex``'s binding). ``make_caster(name, client_id,
robots=...)`` builds one.
"""

from .base import CASTERS, RayCaster, make_caster, register_caster
from .bullet import BulletCaster
from .bullet_scene import Heightfield, LinkTriangles
from .embree import EmbreeCaster
from .scenes import SCENE_APIS

__all__ = [
    "CASTERS",
    "BulletCaster",
    "EmbreeCaster",
    "Heightfield",
    "LinkTriangles",
    "RayCaster",
    "SCENE_APIS",
    "make_caster",
    "register_caster",
]
