"""The Level-2 command interface: clients' commands checked and fed to job assignment (§2.2)."""
