<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of the launcher's transport "shm": Fast DDS's built-in transports (shared
     memory on one host, UDP), with more initial discovery announcements, sent faster, so that a
     participant started late is found within a second instead of waiting for the next periodic
     announcement (seconds with the defaults). Everything else is default. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="sample_consensus_participant" is_default_profile="true">
      <rtps>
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
