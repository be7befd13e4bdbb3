"""The swarm's processes: thin adapters that own a Zenoh session, drain inputs, call a role's step, publish.

``commnav node <role>`` runs one of them in the foreground; ``commnav up`` spawns all of them.
"""
