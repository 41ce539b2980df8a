from silog.cli import main

main()
