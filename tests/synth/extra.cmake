# The sample command tests run the built CLI.
if(TARGET tessera_cli)
  add_dependencies(test_synth tessera_cli)
endif()
