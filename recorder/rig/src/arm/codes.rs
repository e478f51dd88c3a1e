//! The controller's error and warning codes, with the English titles and advice that
//! `xarm-python-sdk` 1.18.4 carries (`xarm/core/config/x_code.py`); generated from it.

/// Error codes: `(code, title, what to do)`.
pub const ERRORS: &[(u8, &str, &str)] = &[
    (
        1,
        "The Emergency Stop Button on the xArm Controller is pushed in to stop",
        "Please release the Emergency Stop Button, and then re-enable the robot",
    ),
    (
        2,
        "The Emergency IO of the Control Box is triggered",
        "Please ground the 2 EIs of the Control Box, and then re-enable the robot",
    ),
    (
        3,
        "The Emergency Stop Button of the Three-state Switch is pressed",
        "Please release the Emergency Stop Button of the Three-state Switch, and then re-enable the robot",
    ),
    (10, "Servo motor error", ""),
    (11, "Servo motor 1 error", ""),
    (12, "Servo motor 2 error", ""),
    (13, "Servo motor 3 error", ""),
    (14, "Servo motor 4 error", ""),
    (15, "Servo motor 5 error", ""),
    (16, "Servo motor 6 error", ""),
    (17, "Servo motor 7 error", ""),
    (
        18,
        "Force Torque Sensor Communication Error",
        "Please check whether the force torque sensor is installed.",
    ),
    (
        19,
        "End Effector Communication Error",
        "Please check whether end effector is installed and the baud rate setting is correct",
    ),
    (21, "Kinematic Error", "Please re-plan the path."),
    (
        22,
        "Self-Collision Error",
        "The robot is about to collide with itself. Please re-plan the path. If the robot reports the self-collision error continually, please turn on the manual mode and drag the robotic back to the normal area.",
    ),
    (
        23,
        "Joints Angle Exceed Limit",
        "Please go to the \"Live Control\" page and press the \"INITIAL POSITION\" button to let the robot go to the initial position.",
    ),
    (
        24,
        "Speed Exceeds Limit",
        "Please check if the xArm is out of working range, or reduce the speed and acceleration values.",
    ),
    (
        25,
        "Planning Error",
        "Please re-plan the path or reduce the speed.",
    ),
    (26, "Linux RT Error", "Please contact technical support."),
    (
        27,
        "Command Reply Error",
        "Please retry, or restart the xArm with the Emergency Stop Button on the xArm Controller. If multiple reboots are not working, please contact technical support.",
    ),
    (
        28,
        "End Module Communication Error",
        "Please restart the xArm with the Emergency Stop Button on the Control Box. If multiple reboots are not working, please contact technical support.",
    ),
    (
        30,
        "Feedback Speed Exceeds limit",
        "Please contact technical support.",
    ),
    (
        31,
        "Collision Caused Abnormal Current",
        "Please check for collisions, check that the payload settings are correct, and that the collision sensitivity matches the speed.",
    ),
    (
        32,
        "Three-point drawing circle calculation error",
        "Three-point drawing circle calculation error, please reset the arc command.",
    ),
    (
        33,
        "Controller GPIO Error",
        "Please check the connection of the controller GPIO module and power on and off again. If the error occurs repeatedly, please contact technical support.",
    ),
    (
        34,
        "Recording Timeout",
        "The trajectory recording duration exceeds the maximum duration limit of 5 minutes. It is recommended to re-record.",
    ),
    (
        35,
        "Safety Boundary Limit",
        "The xArm reaches the safety boundary. Please move the xArm to the safety boundary after turning on the Manual mode on the Live Control interface.",
    ),
    (
        36,
        "The number of delay commands exceeds the limit",
        "The number of delay commands or position detection commands to be executed cannot exceed 36, please check whether there are too many delay commands or position detection commands in the code.",
    ),
    (
        37,
        "Abnormal movement in Manual Mode",
        "Please check whether the TCP payload setting and mounting setting of the robot arm are correct.",
    ),
    (
        38,
        "Abnormal Joint Angle",
        "Please stop the xArm by pressing the Emergency Stop Button on the Control Box and then contact technical support.",
    ),
    (
        39,
        "Abnormal Communication Between Master and Slave IC of Power Board",
        "Please contact technical support",
    ),
    (
        40,
        "Solution failure of error-free joint trajectory",
        "Please adjust the position.",
    ),
    (
        41,
        "The content of the friction file is invalid.",
        "Please restart the robot with the Emergency Stop Button on the Control Box. If multiple reboots do not work, please contact technical support.",
    ),
    (
        42,
        "The content of the calibration file is invalid.",
        "Please restart the robot with the Emergency Stop Button on the Control Box. If multiple reboots do not work, please contact technical support.",
    ),
    (50, "Six-axis Force Torque Sensor read error", ""),
    (51, "Six-axis Force Torque Sensor set mode error", ""),
    (52, "Six-axis Force Torque Sensor set zero error", ""),
    (
        53,
        "Six-axis Force Torque Sensor is overloaded or the reading exceeds the limit",
        "",
    ),
    (
        60,
        "Linear speed exceeded limit in servo_j mode.",
        "Linear speed limit is {} mm/s, current linear speed {} mm/s.",
    ),
    (
        110,
        "Robot Arm Base Board Communication Error",
        "Please contact technical support.",
    ),
    (
        111,
        "Control Box External 485 Device Communication Error",
        "Please contact technical support.",
    ),
];

/// Warning codes: `(code, title, what to do)`.
pub const WARNINGS: &[(u8, &str, &str)] = &[
    (11, "Current controller cache is full", ""),
    (12, "User instruction parameter error", ""),
    (13, "User command control code does not exist", ""),
    (14, "User instructions and parameters have no solution", ""),
    (15, "Modbus cmd full", ""),
];
