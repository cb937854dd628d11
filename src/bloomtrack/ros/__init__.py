"""The vehicle's ROS side: message definitions, bags (rosbags), live bridges (Zenoh, rosbridge)."""
