<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the hydro-servo graph, named by FASTDDS_DEFAULT_PROFILES_FILE in
  every hydro-servo process unless that is set already. Jazzy's Fast DDS 2.x reads
  FASTRTPS_DEFAULT_PROFILES_FILE only, so there this profile is NOT loaded (see
  hydro_msgs_py.node_support.use_fastdds_profile).

  * Shared memory with room for bursts: the default port queue (512 messages) of a
    reader that falls behind by a few tens of milliseconds overflows at 12 messages per
    1 ms sample, and the lost samples would only be repaired at the next heartbeat. (At
    512, with 50 ms heartbeats, `make test` used a quarter more CPU time and 3 timing
    tests failed; at 16384 the command_flood scenario is marginal: the whole 10 kHz
    flood reaches the DAQ bridge.)
  * UDP on the loopback interface only (discovery and anything not on shared memory):
    with this profile no DDS packet leaves the host, whatever the discovery range says.
  * Reliable writers send a heartbeat every 50 ms, so a sample a reader missed is
    resent within tens of milliseconds, not within the default 3 s.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>hydro_shm</transport_id>
        <type>SHM</type>
        <segment_size>16777216</segment_size>
        <port_queue_capacity>16384</port_queue_capacity>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>hydro_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="hydro_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>hydro_shm</transport_id>
          <transport_id>hydro_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <data_writer profile_name="hydro_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
