"""TRIGRS 2.1 projects: tr_in input, list-file output, the project run, TOML scenes."""
