import sys

from dentnav.cli import main

sys.exit(main())
