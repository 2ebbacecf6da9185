"""loadshare_ros: grasp planning for load sharing in human-robot collaborative manipulation."""
