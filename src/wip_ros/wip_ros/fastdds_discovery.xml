<?xml version="1.0" encoding="UTF-8" ?>
<!-- Discovery of the suite's processes (wip_ros.discovery). Fast DDS announces a new
     participant 5 times, 100 ms apart, then every 3 s. When several of the suite's processes
     start together on two cores, a third to a half of them were found only by the periodic
     announcement, 1.4-1.8 s late; announcing 40 times, 50 ms apart, found all of them within
     0.06 s (benchmarks/bench_startup.py's loop start). Only the announcements change: the
     transports and the loopback-only peers stay those ROS_AUTOMATIC_DISCOVERY_RANGE gives. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="wip_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>40</count>
            <period><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
