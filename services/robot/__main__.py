from common.cli import single_command_app
from services.robot.node import main

single_command_app(main)()
