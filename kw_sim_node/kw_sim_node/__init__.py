"""The kneed walker simulated live on ROS 2: the simulation node (sim_node) and its URDF (urdf)."""
