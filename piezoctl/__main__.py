from piezoctl.cli import main

main()
