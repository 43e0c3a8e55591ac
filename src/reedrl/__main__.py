import sys

from reedrl.interfaces.cli import main

sys.exit(main())
