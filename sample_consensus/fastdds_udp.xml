<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of the launcher's UDP transport across hosts (or network namespaces):
     UDPv4 only, no shared memory, so that every message crosses the network stack it is meant to
     cross; receive buffers of 4 MiB; the same faster initial discovery announcements as
     fastdds_discovery.xml. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>sample_consensus_udp</transport_id>
        <type>UDPv4</type>
        <!-- 4 MiB for every socket a participant reads (Linux caps it at net.core.rmem_max):
             the system's default, 208 KiB, holds about 166 small datagrams, which the team fills
             in a fraction of a second while the reading process stalls; every datagram dropped
             holds its writer's reliable stream back until a heartbeat repairs it (3 s). -->
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="sample_consensus_udp_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>sample_consensus_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>20</count>
              <period>
                <sec>0</sec>
                <nanosec>100000000</nanosec>
              </period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
