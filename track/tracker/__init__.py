"""The trackers: Rieck's geometry inside a filter (:mod:`.filter`), Rieck's rule-based state
machine (:mod:`.rieck`) and their parts: basic-iteration (:mod:`.basic`), lock-onto-cylinder
(:mod:`.lock`, with :mod:`._lock_generated`), exit-cylinder (:mod:`.exit`), the orientation from
the bearings (:mod:`.orientation`), the motion model (:mod:`.motion`), the smoother
(:mod:`.smoother`) and section 5.3's constants (:mod:`.paper`).
"""
