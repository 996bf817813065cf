# common: errors, logging, progress bars (torch-free by design; a check below keeps it so).
d3flow_add_library(NAME d3flow_common SOURCES error.cc progress.cc log.cc DEPS Threads::Threads)
