<?xml version="1.0" encoding="UTF-8" ?>
<!--
  batwing's default Fast DDS participant profile (rmw_fastrtps_cpp, Jazzy's default RMW).

  batwing-run sets FASTRTPS_DEFAULT_PROFILES_FILE to this file for itself and its nodes when
  the variable is unset (scripts/env.sh does the same for a shell); a file of your own in that
  variable wins. Everything not set here keeps Fast DDS's and rmw_fastrtps's defaults (the
  discovery range, the domain and the peers are still set by ROS_AUTOMATIC_DISCOVERY_RANGE,
  ROS_DOMAIN_ID and ROS_STATIC_PEERS).

  One change: a new participant announces itself 30 times at 100 ms (3 s) instead of Fast DDS's
  5 (0.5 s). When nodes start beside a running participant (a job's start: batwing-run's own
  node first, then its nodes), some of them learn of it only at its next periodic announcement,
  up to 3 s later. `python bench/discovery.py` (5 nodes, each round a fresh domain and process,
  25 December): with Fast DDS's defaults the slowest node of a round was seen after 2.17-2.39 s
  in 6 of 6 rounds (0.85-1.51 s with the nodes 5 s after the participant); with this profile
  after 0.04-0.60 s (0.11-0.30 s).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="batwing_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>30</count>
            <period><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
