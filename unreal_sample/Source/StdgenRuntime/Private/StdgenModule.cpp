// The StdgenRuntime module (no startup work: libstdgen is linked and staged by the StdgenLibrary module).
#include "Modules/ModuleManager.h"

IMPLEMENT_MODULE(FDefaultModuleImpl, StdgenRuntime)
