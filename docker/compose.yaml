# A multi-container network: gain server, plant and agents in separate containers on one
# bridge network (discovery across containers: ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET).
# Generated for N = 20 by docker/make_compose.py; regenerate for another N.
#   docker compose -f docker/compose.yaml up --build
x-node: &node
  image: lpv-tracking
  build: {context: .., dockerfile: docker/Dockerfile}
  environment: {ROS_DOMAIN_ID: "42", ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET}
services:
  gain_server:
    <<: *node
    command: ["ros2", "run", "gain_server", "gain_server", "--ros-args", "-p", "scenario:=paper_example"]
  plant_sim:
    <<: *node
    command: ["ros2", "run", "plant_sim", "plant_sim", "--ros-args", "-p", "scenario:=paper_example", "-p", "result_file:=/data/plant_result.json"]
  agent_1:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=1"]
  agent_2:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=2"]
  agent_3:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=3"]
  agent_4:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=4"]
  agent_5:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=5"]
  agent_6:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=6"]
  agent_7:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=7"]
  agent_8:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=8"]
  agent_9:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=9"]
  agent_10:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=10"]
  agent_11:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=11"]
  agent_12:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=12"]
  agent_13:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=13"]
  agent_14:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=14"]
  agent_15:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=15"]
  agent_16:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=16"]
  agent_17:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=17"]
  agent_18:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=18"]
  agent_19:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=19"]
  agent_20:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-p", "agent_id:=20"]
