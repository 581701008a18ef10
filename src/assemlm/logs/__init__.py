"""Robot logs in the schema of DESIGN 8: :mod:`.schema` (topics, message types), :mod:`.events`
(episode events, sidecar annotations), :mod:`.writer` (MCAP, rosbag2, ROS 1) and :mod:`.reader`
(one streaming reader over them)."""
