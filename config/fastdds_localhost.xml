<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for full-resolution stereo images with best-effort (sensor-data) subscriptions:
  a 32 MB shared-memory segment, so images between processes on one host go through shared memory
  instead of fragmented UDP (the default 0.5 MB segment cannot hold a 1.2 MB image), and 4 MB UDP socket
  buffers for the network (the kernel's net.core.rmem_max/wmem_max must allow them).
  This variant also confines UDP to the loopback interface: tests, demo and benchmarks use it.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>cyl_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>cyl_udp</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="cyl_locator_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>cyl_shm</transport_id>
        <transport_id>cyl_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
