import sys

from multiarm_sca.cli import main

sys.exit(main())
