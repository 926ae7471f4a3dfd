# The transforms of a tf tree at one or more instants: what /tf and /tf_static carry.
# The field is the one of the upstream definition (ros2/geometry2, Kilted), so the type's
# hash (RIHS01) and its definition are those of the real package.
geometry_msgs/TransformStamped[] transforms
