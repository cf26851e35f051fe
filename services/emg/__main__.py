from common.cli import single_command_app
from services.emg.node import main

single_command_app(main)()
