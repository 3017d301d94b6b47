# The project on the official ROS 2 Jazzy image: the same packages built with plain
# `colcon build` against /opt/ros/jazzy (no PyPI ROS wheels), with ros2cli, launch and
# rosbag2 available (`ros2 launch lpv_bringup network.launch.py`, `ros2 bag record`).
#   docker build -f docker/Dockerfile -t lpv-tracking .
#   docker run --rm lpv-tracking lpv run paper_example --out /data/run
FROM ros:jazzy-ros-base

RUN apt-get update \
    && apt-get install -y --no-install-recommends \
       python3-pip python3-numpy python3-scipy python3-yaml python3-matplotlib \
       ros-jazzy-rosbag2-storage-mcap ros-jazzy-diagnostic-msgs \
    && rm -rf /var/lib/apt/lists/*
# not packaged for Ubuntu 24.04: the solver stack, the bag libraries and the live view's
# WebSocket server (the versions of requirements/)
RUN pip install --no-cache-dir --break-system-packages \
       cvxpy==1.9.3 clarabel==0.11.1 rosbags==0.11.9 mcap==1.6.0 \
       mcap-ros2-support==0.6.0 foxglove-sdk==0.30.3 websockets==17.1

WORKDIR /ws
COPY lpv_msgs src/lpv_msgs
COPY lpv_core src/lpv_core
COPY lpv_bag src/lpv_bag
COPY lpv_analysis src/lpv_analysis
COPY lpv_ros src/lpv_ros
COPY lpv_recorder src/lpv_recorder
COPY gain_server src/gain_server
COPY agent_node src/agent_node
COPY plant_sim src/plant_sim
COPY lpv_bringup src/lpv_bringup
COPY lpv_live src/lpv_live
RUN . /opt/ros/jazzy/setup.sh && colcon build && rm -rf build log \
    && pip install --no-cache-dir --break-system-packages --no-deps -e src/lpv_core

ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["lpv", "run", "paper_example", "--out", "/data/run"]
