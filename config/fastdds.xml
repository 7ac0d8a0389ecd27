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

  The participant lease, 1 s (Fast DDS: 20 s), is how long a process that died without
  saying goodbye (SIGKILL) stays matched, and its shared-memory port keeps receiving with
  nobody emptying it. With 20 s, a controller killed mid-run froze the plant, from about
  1.7 s after the kill (when some 8192 messages had gone to the dead port), for 30 ms to
  28 s at a time, its publish waiting in SharedMemManager::Port::try_push on the port's
  mutex (a CI failure; 3 of 4 runs here). With 1 s the plant's longest tick gap was
  6-23 ms in 6 runs. Announced every 0.2 s, a live participant has to miss five in a
  row to be dropped (docs/timing.md).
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
</profiles>
