from common.cli import single_command_app
from services.sync.node import main

single_command_app(main)()
