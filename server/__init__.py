"""CovCon's server side: the command line now; the REST server, Zenoh bridge and view later."""
