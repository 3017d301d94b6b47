# A multi-container network: gain server, plant and agents in separate containers on one
# bridge network (discovery across containers: ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, UDP
# only). Generated for N = 20 by docker/make_compose.py; regenerate for another N:
#   python docker/make_compose.py 20
#   docker compose -f docker/compose.yaml up --build
# Untested here (no Docker engine on the project's machines): see docs/deployment.md.
x-node: &node
  image: lpv-tracking
  build: {context: .., dockerfile: docker/Dockerfile}
  environment:
    ROS_DOMAIN_ID: "42"
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
    FASTDDS_BUILTIN_TRANSPORTS: UDPv4
  volumes: ["lpv-data:/data"]
volumes:
  lpv-data: {}
services:
  gain_server:
    <<: *node
    command: ["ros2", "run", "gain_server", "gain_server", "--ros-args", "-r", "__node:=gain_server", "-p", "scenario:=paper_example", "-p", "mode:=interpolated", "-p", "executor:=waitset"]
  plant_sim:
    <<: *node
    command: ["ros2", "run", "plant_sim", "plant_sim", "--ros-args", "-r", "__node:=plant_sim", "-p", "scenario:=paper_example", "-p", "timing:=lockstep", "-p", "timeout:=5.0", "-p", "start_when_matched:=true", "-p", "start_timeout:=300.0", "-p", "result_file:=/data/plant_result.json", "-p", "exit_on_done:=true", "-p", "executor:=waitset"]
  agent_1:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_1", "-p", "agent_id:=1", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_1.json"]
  agent_2:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_2", "-p", "agent_id:=2", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_2.json"]
  agent_3:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_3", "-p", "agent_id:=3", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_3.json"]
  agent_4:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_4", "-p", "agent_id:=4", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_4.json"]
  agent_5:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_5", "-p", "agent_id:=5", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_5.json"]
  agent_6:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_6", "-p", "agent_id:=6", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_6.json"]
  agent_7:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_7", "-p", "agent_id:=7", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_7.json"]
  agent_8:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_8", "-p", "agent_id:=8", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_8.json"]
  agent_9:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_9", "-p", "agent_id:=9", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_9.json"]
  agent_10:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_10", "-p", "agent_id:=10", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_10.json"]
  agent_11:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_11", "-p", "agent_id:=11", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_11.json"]
  agent_12:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_12", "-p", "agent_id:=12", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_12.json"]
  agent_13:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_13", "-p", "agent_id:=13", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_13.json"]
  agent_14:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_14", "-p", "agent_id:=14", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_14.json"]
  agent_15:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_15", "-p", "agent_id:=15", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_15.json"]
  agent_16:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_16", "-p", "agent_id:=16", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_16.json"]
  agent_17:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_17", "-p", "agent_id:=17", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_17.json"]
  agent_18:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_18", "-p", "agent_id:=18", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_18.json"]
  agent_19:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_19", "-p", "agent_id:=19", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_19.json"]
  agent_20:
    <<: *node
    command: ["ros2", "run", "agent_node", "agent_node", "--ros-args", "-r", "__node:=agent_20", "-p", "agent_id:=20", "-p", "mode:=interpolated", "-p", "executor:=waitset", "-p", "report_file:=/data/agents/agent_20.json"]
