<?xml version="1.0" encoding="UTF-8" ?>
<!-- Discovery of the suite's processes (wip_ros.discovery). Fast DDS announces a new
     participant 5 times, 100 ms apart, then every 3 s, and on loopback a participant is often
     found only by one of the announcements of the one already running: measured here
     (2026-12-22), a third to a half of the processes started with others were found 1.4-2.8 s
     late. Announcing 40 times, 50 ms apart, and then every 0.5 s, found all but a few of them
     within 0.07 s and the rest within 0.5 s: a run starting then no longer misses a recorder
     started in another shell (test_recipes.py). Only the announcements change: the transports
     and the loopback-only peers stay those ROS_AUTOMATIC_DISCOVERY_RANGE gives. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="wip_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>40</count>
            <period><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>500000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
