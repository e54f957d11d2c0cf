"""render/: Mitsuba 3 renders image sequences of a scene, with exact ground truth.

``render.render_sequence(scene, out_dir, frames=..., quality="clean"|"shaded")`` writes a dataset
folder (see :mod:`render.sequence`); ``render.render_datasets(...)`` renders many, and
``render.render_dataset(render.expand_sweep("sweep.toml", root), root, engine="local"|"ray")``
a sweep's sequences, in local processes or as Ray tasks, with a manifest, retries and resumption
(:mod:`render.sweep`, :mod:`render.engines`, :mod:`render.manifest`); the files' fields are
the models of :mod:`render.schema` (JSON Schemas in ``render/schemas/``). The variant
(cuda_ad_rgb, llvm_ad_rgb, scalar_rgb) is chosen by :mod:`render.variant`.
"""

from .errors import RenderError, RenderWarning
from .dataset import DatasetRun, render_dataset, render_datasets
from .job import RenderJob, run_job
from .sequence import RenderResult, render_sequence
from .sweep import PlannedSequence, expand_sweep, plan_scenes
from .variant import choose_variant, set_variant

__all__ = ["DatasetRun", "PlannedSequence", "RenderError", "RenderJob", "RenderResult",
           "RenderWarning", "choose_variant", "expand_sweep", "plan_scenes", "render_dataset",
           "render_datasets", "render_sequence", "run_job", "set_variant"]
