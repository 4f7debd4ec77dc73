"""The store's on-disk format (schemas/store.md): everything that names, writes, reads or checks one kind of
file, and nothing that runs a whole write or read. Imports only gtg_data's shared modules, never
store.engine or store.tools."""
