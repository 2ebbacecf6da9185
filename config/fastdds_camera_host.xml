<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for the camera host of a two-host cell: the camera driver (or bag_player) and
  cloud_filter run here; human_grasp_detector, the planners and arm_executor on the planner host
  (config/fastdds_planner_host.xml). Only cloud_filter's small outputs cross the wire
  (target_cloud, support_plane, /diagnostics); the raw VGA cloud stays on this host, where it
  goes over shared memory: across hosts there is none, and a best-effort VGA cloud over UDP is
  mostly lost.

  Discovery is unicast, to fixed addresses: a cell's two computers have them, and unicast needs
  no multicast route, which a point-to-point link or a managed switch may not give.

    export LOADSHARE_PLANNER_HOST=192.168.10.2   # the planner host's address, as this host reaches it
    export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT   # discovery as this profile says
    export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix loadshare_ros)/share/loadshare_ros/config/fastdds_camera_host.xml

  Fast DDS replaces ${LOADSHARE_PLANNER_HOST} when it reads the file; without the variable it
  logs "Could not find a value for environment variable" and ignores the whole profile.
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (scripts/env.sh's default) would make rmw_fastrtps
  add transports of its own to these; SUBNET adds a multicast announcement.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <!-- the raw VGA cloud (4.9 MB) from the driver to cloud_filter: several frames must fit -->
      <transport_id>loadshare_shm</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <!-- to the planner host. maxInitialPeersRange: how many participant ids (one per ROS
           process of a host) are tried at each initial peer; two processes beyond the range
           of each other's host never meet, and the default is 4 -->
      <transport_id>loadshare_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>16</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="loadshare_camera_host" is_default_profile="true">
    <rtps>
      <builtin>
        <!-- a unicast metatraffic locator, so that no multicast one is made -->
        <metatrafficUnicastLocatorList>
          <locator><udpv4/></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <!-- this host's other processes -->
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          <locator><udpv4><address>${LOADSHARE_PLANNER_HOST}</address></udpv4></locator>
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
