# Three real ROS 2 ground robots and two simulated agents in one run (docs/ros2.md,
# "A worked example"). Check it without a server:
#   python -c "from covcon import sim; print(sim.load_scenario('docs/examples/ros2-lab.yaml'))"
# Create the run with speed 1 (real vehicles run in real time), e.g.
#   POST /api/scenarios {"name": "ros2-lab", "content": <this file>, "format": "yaml"}
#   POST /api/runs {"scenario_id": <its id>, "fleet": "lab", "speed": 1}
name: ros2-lab
description: >-
  A 6 m x 4 m arena under motion capture: two TurtleBot-like robots on rmw_zenoh (profile
  twist: Odometry on odom in, Twist on cmd_vel out), one Nav2 robot behind
  zenoh-bridge-ros2dds (profile pose_goal: PoseStamped on pose in, goal_pose out) and two
  simulated single integrators that share the partition with them.
choices: |-
  - The field's origin sits at (-3, -2) in the mocap map frame "map" (ENU), its x axis
    along the map's x: the arena is centred on the map origin.
  - Every pose must be in that frame: the robots' odom / pose topics carry frame_id "map"
    (a wheel-odometry "odom" frame is rejected, counter rejected_frame_id).
  - Speed limit 0.2 m/s (a TurtleBot 3 burger's top speed is 0.22 m/s); unicycle gains
    kv 0.5, kw 1.5 1/s, so the turn rate sent is at most kw pi/2 = 2.4 rad/s.
  - Guaranteed Voronoi (gv): a robot whose pose is late is held by the others as a disc of
    radius v_max * age, so two robots never get overlapping cells from stale poses.
field:
  rectangle: [0, 0, 6, 4]
density:
  kind: gaussian
  peaks:
    - {mean: [4.5, 3.0], sigma: 0.8, weight: 1.0}
    - {mean: [1.5, 1.0], sigma: 0.8, weight: 0.5}
frame:
  x: -3.0
  y: -2.0
  z: 0.0
  yaw: 0.0
  convention: enu
  frame_id: map
v_max: 0.2
partition:
  kind: gv
agents:
  # rmw_zenoh robots: the console reads /tb1/odom (nav_msgs/msg/Odometry) and sends
  # /tb1/cmd_vel (geometry_msgs/msg/Twist) at 20 Hz, keys 0/tb1/odom/..., 0/tb1/cmd_vel/...
  - id: tb1
    model: unicycle
    p: [1.0, 1.0]   # a placeholder until the first pose arrives
    body_radius: 0.12
    gains: {kv: 0.5, kw: 1.5}
    ros2: {namespace: /tb1, profile: twist, dialect: rmw_zenoh, domain_id: 0, distro: jazzy}
  - id: tb2
    model: unicycle
    p: [5.0, 1.0]
    body_radius: 0.12
    gains: {kv: 0.5, kw: 1.5}
    ros2: {namespace: /tb2, profile: twist, dialect: rmw_zenoh, domain_id: 0, distro: jazzy}
  # A Nav2 robot whose own graph has no namespace (/pose, /goal_pose); its
  # zenoh-bridge-ros2dds runs with `-n /nav1`, so the keys are nav1/pose and nav1/goal_pose.
  # The console sends the centroid as a goal at 2 Hz; Nav2 plans and drives.
  - id: nav1
    model: unicycle
    p: [3.0, 3.0]
    body_radius: 0.2
    ros2: {namespace: /, bridge_namespace: /nav1, profile: pose_goal, dialect: ros2dds,
           pose_type: PoseStamped}
  # simulated by the engine: no vehicle behind them
  - {id: v1, model: single, p: [2.0, 3.0]}
  - {id: v2, model: single, p: [4.0, 1.5]}
dt: 0.05
t_final: 900.0
