"""`python -m marionette_lang` is the `marionette` command."""

import sys

from marionette_lang.cli import main

sys.exit(main())
