<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of the launcher's default, UDP on one host: UDPv4 on the loopback interface
     only, no shared memory, so that a process killed by SIGKILL cannot stall the writers still
     delivering to it, and nothing leaves this host; receive buffers of 4 MiB; the same faster
     initial discovery announcements as fastdds_discovery.xml. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>sample_consensus_loopback</transport_id>
        <type>UDPv4</type>
        <!-- 4 MiB for every socket a participant reads (Linux caps it at net.core.rmem_max):
             the system's default, 208 KiB, holds about 166 small datagrams, which the team fills
             in a fraction of a second while the reading process stalls; every datagram dropped
             holds its writer's reliable stream back until a heartbeat repairs it (3 s). -->
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="sample_consensus_loopback_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>sample_consensus_loopback</transport_id>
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
