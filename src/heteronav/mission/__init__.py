"""The mission: the UAV's vision-based landing on the moving UGV (thesis section 4.3) and, built
by the lead, the end-to-end pipeline from the survey to the report.

Landing modules: :mod:`~heteronav.mission.ekf` (unicycle EKF, eqs. 4.34-4.36),
:mod:`~heteronav.mission.landing_fsm` (search, track, descend, land, abort),
:mod:`~heteronav.mission.landing_camera` (render, ROI and detection, eq. 4.33),
:mod:`~heteronav.mission.landing` (the closed-loop landing simulation),
:mod:`~heteronav.mission.landing_paths` (UGV paths for the evaluation),
:mod:`~heteronav.mission.landing_eval` (Monte Carlo), :mod:`~heteronav.mission.landing_plot` and
:mod:`~heteronav.mission.landing_stage` (the ``heteronav land`` stage). Design: ``docs/landing.md``.
"""
