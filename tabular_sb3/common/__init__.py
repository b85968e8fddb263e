"""Building blocks shared by the package's modules (argument checks); no algorithm code."""
