"""reload: hot-reload clients; a served or static bundle in, compiled programs out.

    client (long-poll / poll a server, static bundle by ETag) --> revision (the manifest read:
    variants, units) --> apply (units compiled on the caller's context, handed to the
    ProgramCache at a frame boundary)
    ondemand: the original's F5, every loaded file fetched again by name
"""
