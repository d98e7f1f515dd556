<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant defaults for every DMR process (dmr_bringup.supervisor.ros_environment
     points FASTRTPS_DEFAULT_PROFILES_FILE here unless the caller's environment names a file, and
     then sets ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT: under LOCALHOST rmw_fastrtps replaces
     a profile's transports with its own shared memory and UDP).
     Transport: UDP on the loopback interface only, no shared memory. A process killed while it
     holds a lock of its shared-memory port blocks every writer to it until the port's health
     check gives up (session 5: publish() blocked up to 3.0 s in a kill loop under load, and in
     CI the mocap and the bridge froze 2.6 s when the estimator was killed; session 15's kill
     loops, 35 kills, found at most 9 ms on either transport). A dead node must not stall the
     live ones.
     Discovery: on this host only, unicast to 127.0.0.1 (what LOCALHOST does), and denser
     announcements: with Fast DDS's defaults (5 announcements 0.1 s apart, then one every 3 s) a
     participant that came up after another's burst waited for its next 3 s announcement: the
     graph connected 4.0-4.8 s after its processes started, 1.5-2.8 s with these
     (`./dmr bench graph`, 5.). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>dmr_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
        <!-- participants on this host that unicast discovery reaches (rmw_fastrtps' LOCALHOST value) -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="dmr_participant" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>dmr_udp_loopback</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>20</count>
              <period><nanosec>50000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
          <!-- a unicast locator: no multicast one is made -->
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
