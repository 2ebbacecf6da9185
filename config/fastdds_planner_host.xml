<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for the planner host of a two-host cell: human_grasp_detector, ega_preplanner,
  qp_postplanner and arm_executor run here, and whatever reads their results (RViz, the arm's
  stack); the camera and cloud_filter on the camera host (config/fastdds_camera_host.xml). From
  there it receives target_cloud, support_plane and /diagnostics over UDP. Subscribe the raw
  camera cloud from this host only for a moment: every frame would cross the wire, and best
  effort over UDP loses most of them.

  Discovery is unicast, to fixed addresses (see the camera host's profile):

    export LOADSHARE_CAMERA_HOST=192.168.10.1    # the camera host's address, as this host reaches it
    export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
    export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix loadshare_ros)/share/loadshare_ros/config/fastdds_planner_host.xml
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <!-- between this host's processes; no camera cloud here, its largest messages
           (object_cloud, the candidates, the ranking) are object-sized -->
      <transport_id>loadshare_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <!-- to the camera host; maxInitialPeersRange as in the camera host's profile -->
      <transport_id>loadshare_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>16</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="loadshare_planner_host" is_default_profile="true">
    <rtps>
      <builtin>
        <!-- a unicast metatraffic locator, so that no multicast one is made -->
        <metatrafficUnicastLocatorList>
          <locator><udpv4/></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <!-- this host's other processes -->
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          <locator><udpv4><address>${LOADSHARE_CAMERA_HOST}</address></udpv4></locator>
        </initialPeersList>
      </builtin>
      <userTransports>
        <transport_id>loadshare_shm</transport_id>
        <transport_id>loadshare_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
