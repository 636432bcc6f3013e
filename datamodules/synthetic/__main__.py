from datamodules.synthetic.cli import main

raise SystemExit(main())
