<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS settings for the ehfls_ros node processes (loaded by run_nodes through
  FASTRTPS_DEFAULT_PROFILES_FILE unless that is already set).
  The shared-memory segment and port queue hold the burst in which the plant publishes every
  sample missed in a stall of the machine (with the defaults, 512 KB and 512 messages, such
  a burst overflows a receiving port and samples are lost for good). UDPv4 stays available
  for processes that cannot share memory. The participant lease, 1 s (Fast DDS: 20 s), is
  how long a process that died without saying goodbye (SIGKILL) stays matched while its
  shared-memory port fills with nobody emptying it; a full port blocks its writers. Announced
  every 0.2 s, a live participant has to miss five in a row to be dropped.
  Measurements: docs/decisions/007-shm-queue-and-lease.md.
  A reliable writer announces what it has every 10 ms (Fast DDS: 3 s), so a reader that
  missed a datagram on the network (a host PC on another machine) asks for it again while
  the writer's history (200 samples: 0.2 s at 1 kHz, 60 ms of a lockstep run at 3.4x) still
  holds it; with 3 s, such a sample is gone for good, and with 50 ms it was in 1 run of 3
  of a lockstep run at 3.4x real time: docs/decisions/011-heartbeat-across-hosts.md.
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
      <builtin>
        <discovery_config>
          <leaseDuration><sec>1</sec></leaseDuration>
          <leaseAnnouncement><nanosec>200000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="ehfls_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><nanosec>10000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
