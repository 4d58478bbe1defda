<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS participant profile of wavy_triangulation's own processes (`run`, `play`,
  `ros2 run ... triangulation_node`), applied by wavy_triangulation/ros/dds_profile.py unless
  the user configured Fast DDS (a profile file or FASTDDS_BUILTIN_TRANSPORTS).

  It keeps Fast DDS's default transports (UDPv4 and shared memory), so any participant on
  default settings talks to it, on this host and on others, and fixes how they lose
  640x480 images (measured here, 30 Hz stereo mono8, best effort):
  - UDPv4 with 4 MiB socket buffers: a 300 kB image is ~5 datagrams; the kernel's default
    receive buffer (208 kB) holds less than one image, so a busy reader lost half of them.
    Linux caps the size at net.core.rmem_max / wmem_max.
  - shared memory with a 16 MiB segment: the default segment (512 kB) holds one image, so
    the second camera's image, published right after the first, was dropped.
  - data is received over UDP only (defaultUnicastLocatorList): a writer on default settings
    would send to us through its own 512 kB segment and lose images; over UDP the buffer is
    ours. Our writers still reach shared-memory readers through our large segment.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>wavy_triangulation_udpv4</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>wavy_triangulation_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="wavy_triangulation" is_default_profile="true">
    <rtps>
      <defaultUnicastLocatorList>
        <locator>
          <udpv4/>
        </locator>
      </defaultUnicastLocatorList>
      <userTransports>
        <transport_id>wavy_triangulation_shm</transport_id>
        <transport_id>wavy_triangulation_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
