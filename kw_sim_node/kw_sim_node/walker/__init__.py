"""The kneed walker model (thesis Chapter 3), free of ROS."""
