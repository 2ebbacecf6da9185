# cloud_filter's cell for small objects on a table (5-20 cm: cans, jars, mugs, as in the mOSD
# clouds of test/data/real). The defaults' 1 cm grid and 2 cm clustering distance suit the
# paper's objects (a box, a table, a chair), which stand alone; small ones are often stacked or
# touching (a tin, a can standing on it, a jar on that), and the defaults join objects a
# centimetre apart. Half the grid and half the distance keep the gaps, and cluster.unstack tells
# an object standing on another from the one beneath (the target is the largest):
#   ros2 run loadshare_ros cloud_filter --ros-args --params-file config/small_objects.params.yaml
/**/cloud_filter:
  ros__parameters:
    voxel_size: 0.005               # [m]
    cluster.tolerance: 0.01         # [m] two voxels, as the defaults
    cluster.unstack: true
