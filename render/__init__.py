"""render/: Mitsuba 3 renders image sequences of a scene, with exact ground truth."""
