# The eight-gripper head of scenarios/head8.yaml with its camera carriage: a second carriage on
# the gantry's rails, on the far side of the tray, takes the views of each load's grasps while
# the head is away (the README's head table, its camera-carriage rows: benchmarks/bench_head.py
# --camera-carriage).
#   transplanter simulate --scenario scenarios/head8-carriage.yaml --verify depth
head: {grippers: 8, camera_carriage: true}
destination:
  place_poses_W: [[0.34, -0.175, 0.025, 0], [0.34, -0.125, 0.025, 0], [0.34, -0.075, 0.025, 0],
                  [0.34, -0.025, 0.025, 0], [0.34, 0.025, 0.025, 0], [0.34, 0.075, 0.025, 0],
                  [0.34, 0.125, 0.025, 0], [0.34, 0.175, 0.025, 0]]
