"""Topic names of a cell session (ROS habits) and the schema each carries."""

DEPTH = "/camera/depth/image_raw"  # foxglove.RawImage 32FC1 metres (or 16UC1 mm)
COLOR = "/camera/color/image_raw"  # foxglove.RawImage rgb8
LABEL = "/camera/depth/label"  # foxglove.RawImage 16UC1, simulated segmentation (0 bg, object id + 1)
CAMERA_INFO = "/camera/depth/camera_info"  # foxglove.CameraCalibration
POINTS = "/camera/depth/points"  # foxglove.PointCloud, processed cloud in the robot base frame
TF = "/tf"  # foxglove.FrameTransform, base -> camera optical frame
JOINT_COMMAND = "/robot/joint_command"  # gtg.DeltaJointCommand
JOINT_STATE = "/robot/joint_state"  # gtg.DeltaJointState
GRIPPER = "/robot/gripper"  # gtg.GripperState
CANDIDATES = "/grasp/candidates"  # gtg.GraspCandidates
CANDIDATE_MARKERS = "/grasp/candidates/markers"  # foxglove.SceneUpdate, the best few candidates
CHOSEN = "/grasp/chosen"  # foxglove.SceneUpdate, the executed grasp
OUTCOME = "/grasp/outcome"  # gtg.GraspOutcome
SCENE_SUMMARY = "/session/scene_summary"  # gtg.SceneSummary
SIM_OBJECTS = "/sim/objects"  # foxglove.FrameTransform per object (child object_<id>), physics judge only
SIM_HAND = "/sim/hand"  # foxglove.FrameTransform base -> sim_hand (the simulated hand), physics judge only
SIM_JOINT_STATE = "/sim/joint_state"  # gtg.SimJointState, physics judge only

BASE_FRAME = "base_link"  # robot base frame: Delta base centre, z up
