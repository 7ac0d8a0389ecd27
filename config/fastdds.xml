<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS settings for the ehfls_ros node processes (loaded by run_nodes through
  FASTRTPS_DEFAULT_PROFILES_FILE unless that is already set; docs/timing.md).

  Why: after a stall of the machine (seen here: 78-126 ms with every process of the 2-vCPU VM
  standing still) the plant catches up and publishes every missed sample in one burst. With
  the default shared-memory transport (512 KB segment, 512-message port queue) such a burst
  overflowed a receiving port and samples went missing from the bag for good (8 induced
  150 ms stalls in 30 s: 12-27 samples lost per topic); with the queue and segment below,
  none (docs/timing.md). UDPv4 stays available for processes that cannot share memory.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ehfls_shm</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
      <port_queue_capacity>8192</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>ehfls_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ehfls_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ehfls_shm</transport_id>
        <transport_id>ehfls_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
