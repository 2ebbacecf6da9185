<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for loadshare_ros: shared-memory transport with a 64 MB segment, so that
  VGA PointCloud2 messages (4.9 MB) reach best-effort (sensor-data QoS) subscribers on the same
  machine. With Fast DDS's default transports a best-effort subscriber loses almost every such
  cloud (fragments over UDP). UDPv4 stays enabled for discovery and for peers on other hosts.
  Use it with:  export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix loadshare_ros)/share/loadshare_ros/config/fastdds_shm.xml
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>loadshare_shm</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>loadshare_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="loadshare_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>loadshare_shm</transport_id>
        <transport_id>loadshare_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
