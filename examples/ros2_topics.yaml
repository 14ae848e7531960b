# Topic mapping for a ROS 2 bag (MCAP) or live ROS 2 topics of the sample recording's rig, as
# tools/ros2_fixture.py writes them:
#   python3 tools/ros2_fixture.py mcap examples/sample sample.mcap     (needs .pydev/, tools/setup.sh)
#   bodyfuse run sample.mcap --topics examples/ros2_topics.yaml
rig: sample/rig.yaml          # relative to this file
sync_tolerance_s: 0.002       # colour/depth of one camera, and cameras of one frame set (s)
layout: rmw_zenoh             # live topics: rmw_zenoh (<domain>/<topic>/<type>/<hash>) or bridge (<topic>)
domain_id: 0                  # ROS_DOMAIN_ID, for rmw_zenoh
cameras:
  cam0: { color: /cam0/color/image_raw, depth: /cam0/depth/image_raw, camera_info: /cam0/color/camera_info }
  cam1: { color: /cam1/color/image_raw, depth: /cam1/depth/image_raw, camera_info: /cam1/color/camera_info }
  cam2: { color: /cam2/color/image_raw, depth: /cam2/depth/image_raw, camera_info: /cam2/color/camera_info }
