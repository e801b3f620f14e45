# An eight-gripper head on a 128-cell tray, releasing into a pot row beside the tray (one pot a
# gripper, 50 mm apart): the machine of the README's head table (benchmarks/bench_head.py).
#   transplanter simulate --scenario scenarios/head8.yaml --verify depth
head: {grippers: 8}
destination:
  place_poses_W: [[0.34, -0.175, 0.025, 0], [0.34, -0.125, 0.025, 0], [0.34, -0.075, 0.025, 0],
                  [0.34, -0.025, 0.025, 0], [0.34, 0.025, 0.025, 0], [0.34, 0.075, 0.025, 0],
                  [0.34, 0.125, 0.025, 0], [0.34, 0.175, 0.025, 0]]
