"""State estimators: the UAV's unicycle EKF of the UGV for landing (:mod:`~heteronav.estimation.ekf`),
and the UGV's own pose from marker fixes and wheel odometry (:mod:`~heteronav.estimation.ugv_pose`)."""
