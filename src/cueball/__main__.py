from cueball.cli import main

raise SystemExit(main())
