"""render/: Mitsuba 3 renders image sequences of a scene, with exact ground truth.

``render.render_sequence(scene, out_dir, frames=..., quality="clean"|"shaded")`` writes a dataset
folder (see :mod:`render.sequence`); ``render.render_datasets(...)`` renders many in parallel
processes. The variant (cuda_ad_rgb, llvm_ad_rgb, scalar_rgb) is chosen by :mod:`render.variant`.
"""

from .errors import RenderError, RenderWarning
from .dataset import RenderJob, render_datasets, run_job
from .sequence import RenderResult, render_sequence
from .variant import choose_variant, set_variant

__all__ = ["RenderError", "RenderJob", "RenderResult", "RenderWarning", "choose_variant",
           "render_datasets", "render_sequence", "run_job",
           "set_variant"]
