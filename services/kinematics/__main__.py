from common.cli import single_command_app
from services.kinematics.node import main

single_command_app(main)()
