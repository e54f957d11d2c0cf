"""The paper's simulations (Rieck, sections 5.3 and 5.4), vectorised over trials: ``p3p simulate``.

A trial: a previous estimate P0 within BAND = 0.04 R of the danger cylinder (heights 1 to 4 R),
a camera C1 within MOVE = 0.1 R of it, one or two tracker iterations on C1's exact bearings;
positions in the canonical frame of :class:`track.cylinder.DangerCylinder` (radius 1), distances
and errors in R. :mod:`.sampling` draws the trials, :mod:`.trackers` runs track's trackers on
them, :mod:`.study` bins Figures 5-9 and the table, :mod:`.readings` and :mod:`.sweep` give
section 5.4's numbers under the readings of the text's open choices, :mod:`.tables` and
:mod:`.figures` write them out.
"""

from track.tracker.paper import CLOSE, COSTOL, JCLIP

from .binning import binned_mean
from .config import (AWAY, BAND, COSTOL_LOOSE, GRUNERT_MOVE, HEIGHTS, MOVE, default_config,
                     paper_config, paper_frame_constants)
from .figures import plot_figures
from .readings import (BASELINE, MATCH, NUMBER_NAMES, PAPER_NUMBERS, SWITCHES, Reading,
                       cosine_mismatch, law_coefficients, lock_height, parse_reading,
                       reading_lock_points)
from .sampling import (canonical_to_world, cylinder_distance, exact_bearings, sample_band,
                       sample_moves, sample_near, sample_trials)
from .study import simulate
from .sweep import reading_numbers, reading_of, readings_shown, simulate_readings
from .tables import format_readings, format_table, write_outputs, write_readings_csv, write_series
from .trackers import (grunert_nearest, grunert_positions, grunert_tracker, grunert_with_lock,
                       lock_points, two_iterations)

__all__ = ["AWAY", "BAND", "BASELINE", "CLOSE", "COSTOL", "COSTOL_LOOSE", "GRUNERT_MOVE",
           "HEIGHTS", "JCLIP", "MATCH", "MOVE", "NUMBER_NAMES", "PAPER_NUMBERS", "SWITCHES",
           "Reading", "binned_mean", "canonical_to_world", "cosine_mismatch",
           "cylinder_distance", "default_config", "exact_bearings", "format_readings",
           "format_table", "grunert_nearest", "grunert_positions", "grunert_tracker",
           "grunert_with_lock", "law_coefficients", "lock_height", "lock_points", "paper_config",
           "paper_frame_constants", "parse_reading", "plot_figures", "reading_lock_points",
           "reading_numbers", "reading_of", "readings_shown", "sample_band", "sample_moves",
           "sample_near", "sample_trials", "simulate", "simulate_readings", "two_iterations",
           "write_outputs", "write_readings_csv", "write_series"]
