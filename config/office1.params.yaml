# cloud_filter's cell for a camera level with the floor, looking into a room: PCL's office1.pcd
# (test/data/real: a Kinect-class camera 1.35 m above the floor, depth 1.8-5.4 m).
# The defaults suit a camera pitched 30 deg down at a table 1-3 m away; here the most common
# plane above the camera's feet is a desk top, and the largest cluster above it a 1.8 m cupboard.
# Set the crop box to the workspace (where the object can be) and plane.up to the camera's up:
#   ros2 run loadshare_ros cloud_filter --ros-args --params-file config/office1.params.yaml
/**/cloud_filter:
  ros__parameters:
    crop.min: [-0.9, -1.5, 1.5]     # [m] the floor in front of the door, 1.5-3.5 m ahead
    crop.max: [0.6, 1.6, 3.5]
    plane.up: [0.0, -1.0, 0.0]      # a level camera: up is -y in the optical frame
