"""The constants of Rieck's section 5.3, defined once for the whole project.

Distances are in units of the circumradius R (the paper's radius-1 frame); COSTOL bounds a sum of
squared cosine differences, which is scale-free.
"""

#: Section 5.3: an estimate within CLOSE (in circumradii) of the danger cylinder tries to lock.
CLOSE = 0.03
#: Section 5.3: a lock point is accepted when sum_j (c'_j - c^_j)^2 <= COSTOL.
COSTOL = 1e-6
#: Section 5.3 and Appendix B: |J| of basic-iteration is kept at least JCLIP.
JCLIP = 1e-50
