# The scripted oracle on CaP's 22 cells, seeing the table through the top camera: the
# robot API's object names and positions come from the RGB-D view's colour and depth
# detector, not the simulator (docs/perception.md). The oracle's program is right for
# every episode, so what it loses here the detector lost: its rate measures the detector.
# No model, no key. The manifest's `perception` holds the detector's error per kind.
name: oracle_camera_table6
strategy:
  name: oracle
perception: camera
tasks:
  suite: table6
  episodes_per_cell: 50
  seed: 0
execution:
  workers: 2
  episode_time_limit_s: 120
