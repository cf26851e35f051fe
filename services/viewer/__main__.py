from common.cli import single_command_app
from services.viewer.node import main

single_command_app(main)()
