"""What every layer shares: the one error of bad input, safe files, argument checks, the machine and run folders."""
