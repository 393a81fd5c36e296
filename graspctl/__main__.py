from graspctl.cli.app import main

main()
