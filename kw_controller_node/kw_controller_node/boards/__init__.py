"""Boards: one interface (:mod:`.interface`), implemented on a serial port, a CAN bus (both through :mod:`.wire`) and ROS topics (:mod:`.sim_board`)."""
