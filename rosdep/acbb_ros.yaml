# rosdep keys for the PyPI-only libraries acbb_ros needs (package.xml names them).
# Register once on a ROS machine, then `rosdep update`:
#   echo "yaml file://$PWD/rosdep/acbb_ros.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-acbb-ros.list
# Versions: requirements/constraints.txt.
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-rosbags-pip:
  debian:
    pip:
      packages: [rosbags]
  ubuntu:
    pip:
      packages: [rosbags]
python3-mcap-ros2-support-pip:
  debian:
    pip:
      packages: [mcap-ros2-support]
  ubuntu:
    pip:
      packages: [mcap-ros2-support]
python3-orjson-pip:
  debian:
    pip:
      packages: [orjson]
  ubuntu:
    pip:
      packages: [orjson]
