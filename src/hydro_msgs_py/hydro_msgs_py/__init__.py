"""hydro-servo interface: topic names, QoS profiles, joint names and SI conversion for standard sensor_msgs/std_msgs messages."""
