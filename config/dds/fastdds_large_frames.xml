<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (rmw_fastrtps_cpp, the Jazzy default) participant profile for camera-sized messages between
  processes on one machine. Fast DDS's built-in shared-memory transport has a 512 KiB segment, so a D455
  640x480 rgb8 frame (921,600 bytes) does not fit and goes over UDP loopback in fragments instead. This
  profile gives the shared-memory transport a segment that holds several frames (UDPv4 stays for other
  hosts). Use it for the drivers and the nodes alike (every process of the session reads it):

      export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/config/dds/fastdds_large_frames.xml

  Measured effect: docs/performance.md ("Camera frames between processes").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_frames</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="skillformer_large_frames" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_frames</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
