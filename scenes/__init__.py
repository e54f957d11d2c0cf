"""scenes/: control-point layouts (three AprilTags), camera intrinsics and trajectories.

``scenes.load("paper-crossing")`` or ``scenes.load("my_scene.toml")`` returns a validated
:class:`Scene`; ``scenes.presets()`` lists the shipped presets. The file's keys, types and
defaults: :mod:`scenes.schema` (JSON Schema in ``scenes/schemas/``). Conventions: see
:mod:`scenes.model` and :mod:`track.conventions`.
"""

from .errors import SceneError
from .load import PRESET_DIR, load, presets
from .model import Camera, Scene, Tag, Trajectory

__all__ = ["Camera", "PRESET_DIR", "Scene", "SceneError", "Tag", "Trajectory", "load", "presets"]
