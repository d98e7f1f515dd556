<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant defaults for every DMR process (dmr_bringup.supervisor.ros_environment
     points FASTRTPS_DEFAULT_PROFILES_FILE here unless the caller's environment names a file).
     Only discovery timing: a graph's processes come up over a few seconds, and with Fast DDS's
     defaults (5 announcements 0.1 s apart, then one every 3 s) a participant that came up after
     another's burst waited for its next 3 s announcement: the graph connected 4.0-4.8 s after its
     processes started, 1.5-2.8 s with these (`./dmr bench graph`, 5.). Transports and QoS stay
     as ROS and FASTDDS_BUILTIN_TRANSPORTS set them. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="dmr_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>20</count>
              <period><nanosec>50000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
