import sys

from imjax.cli import main

sys.exit(main())
