"""What crosses the stack's process boundaries, in one place.

- :mod:`kw_contract.topics`: topic and service names (relative, so namespaces and remapping work),
  each topic's QoS, and :func:`~kw_contract.topics.resolve` for clients outside a namespace;
- :mod:`kw_contract.qos`: the rclpy ``QoSProfile`` of a topic;
- :mod:`kw_contract.codes`: state codes that mirror the kw_msgs constants;
- :mod:`kw_contract.joints`: joint names, leg pairs, the model angles -> joints maps;
- :mod:`kw_contract.frames`: the tf frame tree, its transforms from the joint angles and the
  stance foot, the footprints, which instants carry /tf and the markers;
- :mod:`kw_contract.frame_msgs`: /tf, /tf_static and walker/markers as messages;
- :mod:`kw_contract.node_support`: what every node shares (declared parameters, the inbox onto
  the executor thread, ``spin_node``);
- :mod:`kw_contract.startup`: SIGINT while a node's modules load ends it with exit code 0.

``topics``, ``codes``, ``joints`` and ``frames`` import nothing of ROS (the pure cores use them);
``frame_msgs`` needs the message packages, ``qos`` and ``node_support`` need rclpy. Nothing is imported here.
"""
