<?xml version="1.0" encoding="UTF-8" ?>
<!-- The Fast DDS profile of a graph split over hosts (maisac launch with peers; set by
     maisac_ros/graph/environment.py unless FASTDDS_DEFAULT_PROFILES_FILE names your own).
     The participant part is fastdds_fast_discovery.xml. The writers' heartbeat is 50 ms instead of
     Fast DDS's 3 s: over UDP a busy reader's socket drops datagrams (its receive buffer full), a
     reliable reader delivers in order, so every sample behind a lost one waits for the repair, and
     the repair starts with the writer's next heartbeat. With 3 s a part of the graph could finish
     before a recorder on the other host had its last CPIs (seen in tests/ros/test_multihost.py);
     with 50 ms the gap closes within ~0.1 s. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="fast_discovery" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
            <initialAnnouncements><count>10</count><period><sec>0</sec><nanosec>100000000</nanosec></period></initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="prompt_repair" is_default_profile="true">
      <times>
        <heartbeat_period><sec>0</sec><nanosec>50000000</nanosec></heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
