import sys

from cheetah_jax.cli import main

sys.exit(main())
