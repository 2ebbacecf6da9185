# Example inputs of qp_postplanner (scripts/run_demo.sh publishes them).
frame_id: camera_depth_optical_frame
description: A 0.8 x 0.6 m table top 0.72 m above the floor, 2.2 m in front of a Kinect 1.2 m high pitched
  down 30 deg; the human holds the left edge; candidates on the front and right edge faces.
support_plane:
  position:
  - 0.0
  - -0.06077
  - 2.505256
  orientation:
  - 0.866025
  - 0.0
  - 0.0
  - 0.5
object_cog:
- 0.0
- -0.450481
- 2.280256
human_grasp:
- -0.4
- -0.734308
- 2.231858
grasp_candidates:
- position:
  - -0.35
  - -0.534308
  - 1.885448
  orientation:
  - 0.0
  - -0.258819
  - 0.965926
  - -0.0
- position:
  - -0.25
  - -0.534308
  - 1.885448
  orientation:
  - 0.0
  - -0.258819
  - 0.965926
  - -0.0
- position:
  - -0.15
  - -0.534308
  - 1.885448
  orientation:
  - 0.0
  - -0.258819
  - 0.965926
  - -0.0
- position:
  - -0.05
  - -0.534308
  - 1.885448
  orientation:
  - 0.0
  - -0.258819
  - 0.965926
  - -0.0
- position:
  - 0.05
  - -0.534308
  - 1.885448
  orientation:
  - 0.0
  - -0.258819
  - 0.965926
  - -0.0
- position:
  - 0.15
  - -0.534308
  - 1.885448
  orientation:
  - 0.0
  - -0.258819
  - 0.965926
  - -0.0
- position:
  - 0.25
  - -0.534308
  - 1.885448
  orientation:
  - 0.0
  - -0.258819
  - 0.965926
  - -0.0
- position:
  - 0.35
  - -0.534308
  - 1.885448
  orientation:
  - 0.0
  - -0.258819
  - 0.965926
  - -0.0
- position:
  - 0.4
  - -0.559308
  - 1.92875
  orientation:
  - -0.683013
  - -0.183013
  - 0.683013
  - 0.183013
- position:
  - 0.4
  - -0.609308
  - 2.015352
  orientation:
  - -0.683013
  - -0.183013
  - 0.683013
  - 0.183013
- position:
  - 0.4
  - -0.659308
  - 2.101955
  orientation:
  - -0.683013
  - -0.183013
  - 0.683013
  - 0.183013
- position:
  - 0.4
  - -0.709308
  - 2.188557
  orientation:
  - -0.683013
  - -0.183013
  - 0.683013
  - 0.183013
- position:
  - 0.4
  - -0.759308
  - 2.27516
  orientation:
  - -0.683013
  - -0.183013
  - 0.683013
  - 0.183013
- position:
  - 0.4
  - -0.809308
  - 2.361762
  orientation:
  - -0.683013
  - -0.183013
  - 0.683013
  - 0.183013
