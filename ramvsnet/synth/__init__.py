"""Synthetic MVS scenes with exact ground truth, ray-cast on the CPU (open3d) and shaded in numpy.

Modules, in pipeline order: :mod:`~ramvsnet.synth.textures` (scikit-image photographs and materials),
:mod:`~ramvsnet.synth.meshes` (primitives, noise blobs, normals), :mod:`~ramvsnet.synth.layout` (objects,
materials, lightings), :mod:`~ramvsnet.synth.rig` (DTU-like, stereo and orbit cameras),
:mod:`~ramvsnet.synth.render` (ray casting and shading, optional shadows and ambient occlusion),
:mod:`~ramvsnet.synth.photometric` (the optional per-view camera model), :mod:`~ramvsnet.synth.regions`
(boundary and textureless masks),
:mod:`~ramvsnet.synth.surface_points` and :mod:`~ramvsnet.synth.view_selection` (GT points, pair.txt),
:mod:`~ramvsnet.synth.scene_writer` (scene folders; the folder layout is documented there).

Entry points: :func:`generate_scenes` (``ramvsnet synth``) and :func:`write_scene` (one folder).
"""

from ramvsnet.synth.config import SynthConfig
from ramvsnet.synth.scene_writer import generate_scenes, render_scene, write_scene

__all__ = ["SynthConfig", "generate_scenes", "render_scene", "write_scene"]
