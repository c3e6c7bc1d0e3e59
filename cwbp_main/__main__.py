"""``python -m cwbp_main --out DIR``: the main job."""

from cwbp_main.job import main

raise SystemExit(main())
