"""The ROS 2 side every node shares: the topic contract, node support and the input pump."""
